"""benchmarks/start_diagnosis.py: its returns and rotations by hand, and the five measurements on the shipped prior."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "start_diagnosis.py"


@pytest.fixture(scope="module")
def sd():
    spec = importlib.util.spec_from_file_location("start_diagnosis", PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_discounted_returns_by_hand(sd):
    np.testing.assert_allclose(sd.discounted_returns(np.array([1.0, 2.0, 3.0]), 0.5), [2.75, 3.5, 3.0])
    assert sd.discounted_returns(np.array([]), 0.9).shape == (0,)


def test_a_rotation_turns_z_by_the_angle_and_keeps_its_length(sd):
    z = torch.tensor([3.0, 0.0, 4.0, 0.0], dtype=torch.float64)
    turned = sd.rotated(z, 30.0, torch.Generator().manual_seed(1))
    assert math.isclose(float(turned.norm()), 5.0, rel_tol=1e-9)
    assert math.isclose(float(turned @ z) / 25.0, math.cos(math.radians(30.0)), rel_tol=1e-9)


def test_the_five_measurements_on_the_shipped_prior(sd, shipped_prior_dir, tmp_path):
    out = tmp_path / "diag.json"
    result = sd.main(["--task", "cheetah-run", "--reward", "forward_velocity", "--prior", str(shipped_prior_dir),
                      "--set", "relabel_size=5000", "--episodes", "1", "--rotations", "3", "--directions", "1",
                      "--evaluate-steps", "300", "--refit-steps", "300", "--set", "refit_every=150",
                      "--pushes", "0", "0.3", "--probe-seeds", "2", "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    (zero_shot,) = result["zero_shot"]["episodes"]
    assert zero_shot["length"] == 1000
    # policy evaluation leaves the start as it was: the unpushed policy after it is the zero-shot one
    unpushed, pushed = result["pushes"]
    assert unpushed["episodes"] == result["zero_shot"]["episodes"]
    assert pushed["episodes"][0]["return"] != zero_shot["return"]
    assert result["rotations"][0]["degrees"] == 3.0 and len(result["rotations"]) == 1
    refit = result["refit"]
    assert 0.0 < refit["degrees"] < 90.0 and math.isclose(math.cos(math.radians(refit["degrees"])), refit["cosine"],
                                                           abs_tol=1e-9)
    critic = result["critic"]
    assert critic["steps_compared"] == 1000 - sd.TRUNCATED_TAIL  # the cheetah's episode is truncated, not ended
    assert -1.0 <= critic["correlation"] <= 1.0
    probes = result["probes"]  # the cheetah gets no probing keeper: a probe would be the whole episode
    assert probes["steps"] == 0 and probes["lengths"] == [1000, 1000]
    assert math.isclose(probes["std"], float(np.std(probes["scores"], ddof=1)))


def test_a_probe_is_scored_on_its_first_steps_from_each_seeds_start(sd):
    from forge.tasks import get_task
    from forge.tasks.rollout import run_episode

    task = get_task("cheetah-run")

    def still(obs):
        return np.zeros(6, dtype=np.float32)

    spread = sd.probe_spread(task, still, steps=40, seeds=3)
    env = task.make_env()
    by_hand = []
    for s in range(3):
        e = run_episode(task, env, still, seed=s)
        by_hand.append(float(np.mean(e.signals["x_velocity"][:40])))  # the cheetah's fitness: mean velocity
    assert spread["lengths"] == [40, 40, 40] and np.allclose(spread["scores"], by_hand)
    assert len(set(spread["scores"])) == 3  # three starts, three scores: the spread a margin is sized by
    assert math.isclose(spread["mean"], float(np.mean(by_hand))) and spread["std"] > 0


def test_a_missing_reward_is_a_clear_error(sd, shipped_prior_dir):
    with pytest.raises(SystemExit, match="name the reward"):
        sd.main(["--task", "cheetah-run", "--prior", str(shipped_prior_dir)])
