"""φ reading a subset of the observation's columns (``phi.inputs``): the spec, the network, the artifact."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from forge.errors import ConfigError
from forge.prior import FeatureNet, PriorConfig, PriorTrainer, SkillPrior
from forge.prior.config import input_columns
from helpers import TINY_PRIOR


def test_a_spec_names_columns_in_order_and_a_bad_one_says_what_is_wrong():
    assert input_columns("") is None and input_columns("  ") is None
    assert input_columns("0:3") == [0, 1, 2]
    assert input_columns("4, 0:2,7:9") == [4, 0, 1, 7, 8]
    assert input_columns("0:45", obs_dim=45) == list(range(45))
    for bad, says in (("3:1", "end > start"), ("a-b", "neither a column"), ("1:2:3", "neither a column"),
                      ("1,0:3", "repeated"), ("-1", "negative")):
        with pytest.raises(ConfigError, match=says):
            input_columns(bad)
    with pytest.raises(ConfigError, match="column 45, and the observation has 45"):
        input_columns("0:46", obs_dim=45)
    # names of the body's observation layout, the same columns as their ranges
    from forge.tasks import get_embodiment

    humanoid = get_embodiment("humanoid")
    names = "torso_z,torso_quat_wxyz,torso_linear_velocity,torso_angular_velocity,joint_angles,joint_velocities"
    assert sorted(input_columns(names, 376, humanoid.observation_layout)) == list(range(45))
    assert input_columns("joint_angles, 0", 376, humanoid.observation_layout) == [*range(5, 22), 0]
    assert input_columns("joint_angles") == []  # the form alone is checked before the body is known
    with pytest.raises(ConfigError, match="'jiont_angles', which is not in this body's observation layout.*cfrc_ext"):
        input_columns("jiont_angles", 376, humanoid.observation_layout)
    with pytest.raises(ConfigError, match="none known here"):
        input_columns("joint_angles", 376)
    assert PriorConfig.from_preset("cpu").phi.inputs == ""  # every column, as before the setting existed
    assert PriorConfig.from_preset("cpu").with_strings(["phi.inputs=0:45"]).phi.inputs == "0:45"
    with pytest.raises(ConfigError, match="phi.inputs"):
        PriorConfig.from_preset("cpu").with_strings(["phi.inputs=0:45:1"])
    # a prior made before the setting existed reads back as reading every column
    cpu = PriorConfig.from_preset("cpu").to_dict()
    del cpu["phi"]["inputs"]
    assert PriorConfig.from_dict(cpu).phi.inputs == ""


def test_features_depend_on_the_named_columns_alone():
    torch.manual_seed(0)
    net = FeatureNet(6, feature_dim=4, hidden=16, n_nets=2, columns=[0, 2, 3])
    net.set_normaliser(torch.zeros(6), torch.ones(6))
    assert net.net.l1.weight.shape[1] == 3  # the first layer is as wide as the columns, not the observation
    obs = torch.randn(5, 6)
    other = obs.clone()
    other[:, [1, 4, 5]] = torch.randn(5, 3) * 100.0
    torch.testing.assert_close(net(obs), net(other), rtol=0, atol=0)
    named = obs.clone()
    named[:, 2] += 1.0
    assert not torch.allclose(net(obs), net(named))
    one = net.member(1)
    assert one.columns == [0, 2, 3]
    torch.testing.assert_close(one(obs), net(obs)[1], rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"indices in \[0, 6\)"):
        FeatureNet(6, columns=[0, 6])


def test_a_prior_trained_on_columns_saves_and_loads_them(tmp_path):
    from forge.prior.exploration import explore

    config = PriorConfig.from_preset("cpu", **{**TINY_PRIOR, "explore.steps": 400, "explore.seed_steps": 200,
                                               "train_steps": 30, "phi.inputs": "0:8"})
    buffer, _ = explore("cheetah", config, progress=False, device="cpu")
    trainer = PriorTrainer(buffer, config, np.zeros(6, np.float32), np.ones(6, np.float32), "cpu")
    trainer.train(config.train_steps, progress=False)
    prior = trainer.to_prior(config, {"embodiment": "cheetah"})
    assert prior.phi.columns == list(range(8))
    prior.save(tmp_path / "p")
    back = SkillPrior.load(tmp_path / "p")
    assert back.manifest["phi_input_columns"] == list(range(8)) and back.config.phi.inputs == "0:8"
    obs = torch.as_tensor(buffer.observations[:20])
    torch.testing.assert_close(back.features(obs), prior.features(obs), rtol=0, atol=0)
    moved = obs.clone()
    moved[:, 8:] += 5.0  # the cheetah's velocities: outside the columns φ reads
    torch.testing.assert_close(back.features(moved), back.features(obs), rtol=0, atol=0)
    with pytest.raises(ConfigError, match="the observation has 17"):
        PriorTrainer(buffer, config.replace(**{"phi.inputs": "10:20"}), np.zeros(6, np.float32),
                     np.ones(6, np.float32), "cpu")


def test_coverage_says_what_phi_reads():
    from forge.prior.coverage import features_line
    from forge.tasks import get_embodiment

    layout = {k: list(v) for k, v in get_embodiment("humanoid").observation_layout.items()}
    assert features_line(None, 376, layout) == "features: phi reads the whole observation (376 columns)"
    assert features_line(list(range(45)), 376, layout) == (
        "features: phi reads 45 of 376 observation columns (torso_z, torso_quat_wxyz, joint_angles, "
        "torso_linear_velocity, torso_angular_velocity, joint_velocities)")
    # a manifest read back has its layout's names sorted; the line still goes in column order
    assert features_line(list(range(45)), 376, dict(sorted(layout.items()))) == features_line(list(range(45)), 376, layout)
    assert features_line([0, 1, 2, 300], 376, layout) == "features: phi reads 4 of 376 observation columns (torso_z and 3 more)"
    assert features_line([2, 3], 376, layout) == "features: phi reads 2 of 376 observation columns"


def test_pretrain_refuses_a_column_the_body_lacks_before_exploring(tmp_path, monkeypatch):
    from forge.prior import pretrain

    def no_explore(*a, **k):
        raise AssertionError("explored with a spec that cannot be trained")

    monkeypatch.setattr(sys.modules["forge.prior.pretrain"], "explore", no_explore)
    with pytest.raises(ConfigError, match="'velocity', which is not in this body's observation layout"):
        pretrain("cheetah", PriorConfig.from_preset("cpu", **{"phi.inputs": "velocity"}), tmp_path / "p", progress=False)
    assert not (tmp_path / "p").exists()
