"""`forge pretrain` and `forge coverage` end to end on the cheetah (small step counts)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from forge.cli import build_app
from forge.prior import SkillPrior

runner = CliRunner()
SMALL = ["--set", "threads=1", "--set", "cov_samples=2000", "--set", "explore.truncate_stuck=0", "--quiet"]  # exact episode counts


def invoke(*args: str):
    return runner.invoke(build_app(), list(args))


@pytest.fixture(scope="module")
def cheetah_prior(tmp_path_factory):
    out = tmp_path_factory.mktemp("prior") / "cheetah"
    res = invoke("pretrain", "--embodiment", "cheetah", "--preset", "cpu", "--explore-steps", "2000",
                 "--train-steps", "200", "--out", str(out), *SMALL)
    assert res.exit_code == 0, res.output
    return out


def test_pretrain_writes_a_loadable_prior(cheetah_prior):
    prior = SkillPrior.load(cheetah_prior)
    m = prior.manifest
    assert m["embodiment"] == "cheetah" and m["obs_dim"] == 17 and m["act_dim"] == 6 and m["feature_dim"] == 50
    assert m["env_steps"] == 2000 and m["training"]["train"]["grad_steps"] == 200
    assert m["observation_layout"]["root_x_velocity"] == [8, 9] and "cheetah-run" in m["tasks"]
    from forge.software import software

    assert m["software"] == json.loads(json.dumps(software()))  # what made it, shown by forge coverage
    assert len(prior.buffer) == 2000 and prior.buffer.num_episodes == 2
    cfg = json.loads((cheetah_prior / "config.json").read_text())
    assert cfg["preset"] == "cpu" and cfg["explore"]["steps"] == 2000 and cfg["cov_samples"] == 2000
    obs = torch.as_tensor(np.asarray(prior.buffer.observations[:5]))
    assert prior.features(obs).shape == (5, 50)
    assert prior.act(obs[0].numpy(), np.ones(50, np.float32)).shape == (6,)


def test_rerun_is_a_no_op_and_training_resumes_without_exploring(cheetah_prior, monkeypatch):
    before = (cheetah_prior / "networks.safetensors").read_bytes()
    res = invoke("pretrain", "--embodiment", "cheetah", "--explore-steps", "2000", "--train-steps", "200",
                 "--out", str(cheetah_prior), *SMALL)
    assert res.exit_code == 0 and (cheetah_prior / "networks.safetensors").read_bytes() == before

    # a run killed after exploration: the explore phase is on disk, the artifact is not
    (cheetah_prior / "manifest.json").unlink()

    def no_explore(*a, **k):
        raise AssertionError("exploration ran again")

    import sys

    monkeypatch.setattr(sys.modules["forge.prior.pretrain"], "explore", no_explore)
    res = invoke("pretrain", "--embodiment", "cheetah", "--explore-steps", "2000", "--train-steps", "200",
                 "--out", str(cheetah_prior), *SMALL)
    assert res.exit_code == 0, res.output
    assert (cheetah_prior / "manifest.json").is_file()
    # same seed, same buffer, same machine: the retrained networks are identical
    assert (cheetah_prior / "networks.safetensors").read_bytes() == before


def test_changed_exploration_settings_are_refused(cheetah_prior):
    (cheetah_prior / "manifest.json").rename(cheetah_prior / "manifest.bak")
    try:
        res = invoke("pretrain", "--embodiment", "cheetah", "--explore-steps", "3000", "--out", str(cheetah_prior), *SMALL)
        assert res.exit_code == 2 and "different settings (explore.steps)" in res.output
        # the TD3 explorer's target smoothing is an exploration setting too, though it has no explore_ prefix
        res = invoke("pretrain", "--embodiment", "cheetah", "--explore-steps", "2000", "--out", str(cheetah_prior),
                     "--set", "noise_std=0.1", *SMALL)
        assert res.exit_code == 2 and "different settings (noise_std)" in res.output
    finally:
        (cheetah_prior / "manifest.bak").rename(cheetah_prior / "manifest.json")


def test_coverage_json_and_table(cheetah_prior):
    res = invoke("coverage", str(cheetah_prior), "--json")
    assert res.exit_code == 0, res.output
    rep = json.loads(res.output)
    assert rep["sources"]["all"]["episodes"] == 2 and rep["sources"]["rnd"]["transitions"] == 2000
    assert rep["sources"]["all"]["successes"] is None and rep["sources"]["all"]["max_forward_velocity"] > 0
    assert rep["sources"]["all"]["terminated"] == 0  # the cheetah never falls
    assert rep["exploration"]["env_steps"] == 2000 and rep["exploration"]["episodes"] == 2
    res = invoke("coverage", str(cheetah_prior))
    assert res.exit_code == 0 and "max_forward_velocity" in res.output and "ended" in res.output
    assert "exploration: 2,000 env steps in 2 episodes" in res.output
    assert rep["software"]["forge"] and "made with: forge " in res.output


def test_rnd_plus_expert_from_npz(tmp_path):
    from forge.prior import collect_episodes
    from forge.tasks import get_task

    rng = np.random.default_rng(0)
    demo = collect_episodes(get_task("cheetah-run"), lambda o: rng.uniform(-1, 1, 6).astype(np.float32), 1, 0, tmp_path / "demo.npz")
    out = tmp_path / "hybrid"
    res = invoke("pretrain", "--embodiment", "cheetah", "--buffer", "rnd+expert", "--expert", str(demo), "--expert-episodes", "1",
                 "--explore-steps", "1000", "--train-steps", "20", "--out", str(out), *SMALL)
    assert res.exit_code == 0, res.output
    rep = json.loads(invoke("coverage", str(out), "--json").output)
    assert rep["buffer_variant"] == "rnd+expert"
    assert rep["sources"]["rnd"]["episodes"] == 1 and rep["sources"]["expert"]["episodes"] == 1
    assert rep["sources"]["all"]["transitions"] == 2000


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "huge"], "unknown prior preset"),
        (["--buffer", "expert"], "needs demonstrations"),
        (["--buffer", "mixed"], "unknown buffer variant"),
        (["--set", "nonsense=1"], "unknown prior setting"),
    ],
)
def test_user_errors_are_one_sentence(tmp_path, args, message):
    res = invoke("pretrain", "--embodiment", "cheetah", "--out", str(tmp_path / "p"), *args)
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output


def test_unknown_embodiment_and_missing_prior(tmp_path):
    res = invoke("pretrain", "--embodiment", "octopus", "--out", str(tmp_path / "p"))
    assert res.exit_code == 2 and "unknown embodiment" in res.output
    res = invoke("coverage", str(tmp_path / "none"))
    assert res.exit_code == 2 and "forge pretrain" in res.output


def test_the_exploration_line_names_restarts_and_cuts_only_where_they_were_on():
    from forge.prior.coverage import exploration_line

    plain = {"env_steps": 30000, "episodes": 446, "wall_time_s": 450.0}
    assert exploration_line(plain) == "exploration: 30,000 env steps in 446 episodes (7.5 min)"
    both = dict(plain, restarts=196, longest_run=5562, novelty_cuts=3)
    assert exploration_line(both) == ("exploration: 30,000 env steps in 446 episodes (7.5 min); 196 restarts from "
                                      "stored states, longest run since a reset 5,562 steps; 3 episodes cut by novelty")
    older = dict(plain, restarts=187)  # restarts from before the longest run was recorded
    assert exploration_line(older).endswith("; 187 restarts from stored states")
    assert exploration_line(None).startswith("exploration: no summary recorded")
