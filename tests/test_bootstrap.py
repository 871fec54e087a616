"""The bootstrap path: an RND-only prior -> a FORGE run -> its fittest policies' episodes -> a hybrid
prior that reuses the same exploration buffer, with every env step of the chain counted."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from forge.adapt import AdaptConfig, train_candidate
from forge.cli import build_app
from forge.evolution.state import RunState
from forge.evolution.store import RunStore
from forge.prior import SkillPrior
from forge.prior.buffer import EpisodeBuffer
from forge.tasks import get_task

REWARD = "def compute_reward(observation):\n    return float(observation[8]), {'v': float(observation[8])}\n"
SMALL = ["--set", "threads=1", "--set", "cov_samples=500", "--set", "hidden_dim=32", "--set", "phi.hidden_dim=32",
         "--set", "explore.hidden_dim=32", "--set", "explore.seed_steps=400", "--quiet"]


def invoke(*args: str):
    return CliRunner().invoke(build_app(), list(args))


@pytest.fixture(scope="module")
def rnd_prior(tmp_path_factory):
    out = tmp_path_factory.mktemp("rnd") / "prior"
    res = invoke("pretrain", "--embodiment", "cheetah", "--explore-steps", "1000", "--train-steps", "20",
                 "--set", "explore.episode_steps=250", "--set", "explore.truncate_stuck=0", "--out", str(out), *SMALL)
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def run_dir(rnd_prior, tmp_path_factory):
    """A finished two-individual run on the RND prior (written through the run store, as the loop does)."""
    task = get_task("cheetah-run")
    prior = SkillPrior.load(rnd_prior)
    cfg = AdaptConfig.from_preset("cpu", batch_size=32, eval_episodes=1, relabel_size=500, torch_threads=1)
    run = tmp_path_factory.mktemp("run") / "run"
    store = RunStore(run)
    store.write_config({"task": "cheetah-run", "prior": str(rnd_prior)})
    store.write_state(dataclasses.replace(RunState.initial(islands=1, seed=0), generation=1))
    for i, fitness in enumerate((0.5, 2.0)):  # the second individual is the fitter one
        result = train_candidate(task, REWARD, None, 150, cfg, prior=prior, seed=i)
        assert result.ok, result.error
        store.write_result(f"g00-c0{i}", dataclasses.replace(result, fitness=fitness))
    return run


def test_exploration_episodes_are_cut_at_the_configured_length(rnd_prior):
    buf = SkillPrior.load(rnd_prior).buffer
    assert [e.length for e in buf.episodes()] == [250, 250, 250, 250]
    assert buf.truncated[249] and buf.truncated[999] and not buf.terminated.any()


def test_exploration_episodes_end_where_the_embodiment_is_stuck(monkeypatch):
    import forge.tasks
    from forge.prior import PriorConfig, explore

    emb = forge.tasks.get_embodiment("cheetah")
    fast = lambda obs: bool(obs[8] > 0.3)  # noqa: E731  "stuck" = moving forward faster than 0.3 m/s
    monkeypatch.setattr(forge.tasks, "get_embodiment", lambda name: dataclasses.replace(emb, explore_stuck=fast))
    cfg = PriorConfig.from_preset("cpu", threads=1, **{"explore.steps": 1500, "explore.seed_steps": 1500, "explore.hidden_dim": 32})
    buf, _ = explore("cheetah", cfg, progress=False)
    nxt = np.asarray(buf.next_observations)
    assert buf.num_episodes > 3
    for ep in buf.episodes():
        inside = nxt[ep.start : ep.stop - 1, 8]
        assert (inside <= 0.3).all()  # nothing stuck before the cut
        assert buf.truncated[ep.stop - 1] and (nxt[ep.stop - 1, 8] > 0.3 or ep.stop == len(buf))
    off, _ = explore("cheetah", cfg.replace(**{"explore.truncate_stuck": 0}), progress=False)
    assert off.num_episodes == 2  # 1000 + 500 steps: the env's own episode length
    from forge.errors import ConfigError

    with pytest.raises(ConfigError, match="explore.truncate_stuck must be 0 or 1"):
        cfg.replace(**{"explore.truncate_stuck": 2})
    with pytest.raises(ConfigError, match="explore.episode_steps must be >= 0"):
        cfg.replace(**{"explore.episode_steps": -1})


def test_default_exploration_restarts_an_upside_down_cheetah():
    from forge.prior import PriorConfig, explore

    cfg = PriorConfig.from_preset("cpu", threads=1, **{"explore.steps": 2000, "explore.seed_steps": 2000, "explore.hidden_dim": 32})
    assert cfg.explore.truncate_stuck == 1
    buf, _ = explore("cheetah", cfg, progress=False)
    pitch = np.asarray(buf.next_observations)[:, 1]
    assert buf.num_episodes > 2  # random actions alone flip the cheetah within a few hundred steps
    for ep in buf.episodes():
        assert (np.cos(pitch[ep.start : ep.stop - 1]) >= 0).all()
        assert np.cos(pitch[ep.stop - 1]) < 0 or ep.length == 1000 or ep.stop == len(buf)


def test_hybrid_prior_from_a_run_reuses_the_exploration_and_counts_every_step(rnd_prior, run_dir, tmp_path):
    out = tmp_path / "hybrid"
    args = ("pretrain", "--embodiment", "cheetah", "--buffer", "rnd+expert", "--expert", str(run_dir),
            "--explore-from", str(rnd_prior), "--expert-episodes", "2", "--expert-top", "2",
            "--train-steps", "20", "--out", str(out), *SMALL)
    res = invoke(*args)
    assert res.exit_code == 0, res.output
    hybrid, source = SkillPrior.load(out), SkillPrior.load(rnd_prior)
    m = hybrid.manifest
    # the RND part is the source prior's exploration, row for row; nothing was explored again
    assert m["env_steps"] == 1000 and m["explore_from"] == str(rnd_prior)
    rnd_rows = np.flatnonzero(np.repeat([e.source == "rnd" for e in hybrid.buffer.episodes()],
                                        [e.length for e in hybrid.buffer.episodes()]))
    np.testing.assert_array_equal(np.asarray(hybrid.buffer.observations)[rnd_rows], np.asarray(source.buffer.observations))
    # two recorded episodes, fittest individual first (round-robin over the top two)
    assert m["expert_transitions"] == 2000 and hybrid.buffer.num_episodes == 6
    p = m["provenance"]
    assert [i["id"] for i in p["individuals"]] == ["g00-c01", "g00-c00"]
    assert p["run_candidate_env_steps"] == 300 and p["run_prior_env_steps"] == 0  # its prior's buffer is the one reused
    assert m["pretraining_env_steps"] == 1000 + 2000 + 300
    # a rerun finds everything on disk
    before = (out / "networks.safetensors").read_bytes()
    assert invoke(*args).exit_code == 0 and (out / "networks.safetensors").read_bytes() == before


def test_a_run_prior_that_is_not_reused_is_counted_too(rnd_prior, run_dir, tmp_path):
    from forge.bootstrap import collect_from_run

    _, record = collect_from_run(run_dir, tmp_path, episodes=1, top=1, explore_from=None)
    assert record["run_prior_env_steps"] == 1000 and record["upstream_env_steps"] == 1300
    assert record["collected_env_steps"] == 1000 and record["individuals"][0]["id"] == "g00-c01"


def test_bootstrap_errors_are_one_clear_sentence(rnd_prior, tmp_path):
    empty = tmp_path / "empty-run"
    RunStore(empty).write_config({"task": "cheetah-run", "prior": str(rnd_prior)})
    RunStore(empty).write_state(RunState.initial(islands=1, seed=0))
    res = invoke("pretrain", "--embodiment", "cheetah", "--buffer", "rnd+expert", "--expert", str(empty),
                 "--explore-from", str(rnd_prior), "--out", str(tmp_path / "x"), *SMALL)
    assert res.exit_code == 2 and "no successful individual" in " ".join(res.output.split())
    res = invoke("pretrain", "--embodiment", "cheetah", "--expert", str(empty), "--out", str(tmp_path / "z"), *SMALL)
    assert res.exit_code == 2 and "--expert is only read with --buffer rnd+expert" in " ".join(res.output.split())
    res = invoke("pretrain", "--embodiment", "cheetah", "--explore-from", str(tmp_path / "nowhere"),
                 "--out", str(tmp_path / "y"), *SMALL)
    assert res.exit_code == 2 and "neither a prior directory nor a pretraining directory" in " ".join(res.output.split())


def test_explore_from_rejects_another_embodiment(rnd_prior, tmp_path):
    from forge.errors import ForgeError
    from forge.prior.pretrain import exploration_of

    with pytest.raises(ForgeError, match="embodiment 'cheetah', not 'adroit'"):
        exploration_of(rnd_prior, "adroit")
    buf = exploration_of(rnd_prior, "cheetah")
    assert isinstance(buf, EpisodeBuffer) and len(buf) == 1000 and buf.meta["explore"]["env_steps"] == 1000
