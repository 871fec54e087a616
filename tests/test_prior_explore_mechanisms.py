"""Exploration restarts from stored simulator states and the novelty cut: what they do to the buffer,
that a stopped exploration with restarts continues to the same buffer, and the refusals."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from forge.errors import ConfigError, ForgeError
from forge.prior import PriorConfig
from forge.prior.exploration import _familiar, explore
from forge.prior.physics import physics_state_of

from test_prior_resume import during_episode, same_buffers, signals_restored, tiny_config  # noqa: F401


def _killed_and_resumed(cfg, reference, tmp_path, monkeypatch) -> dict:
    """Explore under ``cfg`` with checkpoints, crash as episode 9 starts, continue from the directory and
    check the buffer is ``reference``'s; return the resumed run's summary."""
    def crash():
        raise RuntimeError("the machine went away")

    directory = tmp_path / "partial"
    during_episode(monkeypatch, 9, crash)
    with pytest.raises(RuntimeError):
        explore("cheetah", cfg, progress=False, device="cpu", checkpoint_dir=directory, checkpoint_every=100)
    monkeypatch.undo()
    resumed, summary = explore("cheetah", cfg, progress=False, device="cpu", checkpoint_dir=directory)
    same_buffers(resumed, reference)
    return summary


def test_a_mujoco_state_saved_and_set_gives_the_same_observation_and_future():
    env = gym.make("HalfCheetah-v5")
    physics = physics_state_of(env)
    assert physics is not None and physics.size == 9 + 9
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(6, 0.5, np.float32))
    saved, obs = physics.snapshot(env), env.unwrapped._get_obs()
    after = env.step(np.full(6, -0.3, np.float32))[0]
    env.reset(seed=7)  # somewhere else entirely
    physics.restore(env, saved)
    assert np.array_equal(env.unwrapped._get_obs(), obs)
    assert np.allclose(env.step(np.full(6, -0.3, np.float32))[0], after)
    env.close()
    assert physics_state_of(gym.make("CartPole-v1")) is None  # no MuJoCo state to set


def test_familiar_compares_the_last_n_novelties_with_the_recent_batches():
    recent = [1.0, 3.0]  # mean 2
    assert not _familiar([0.1, 0.1], 3, 0.25, recent)  # fewer than N states yet
    assert _familiar([5.0, 0.4, 0.4, 0.4], 3, 0.25, recent)  # last three: mean 0.4 < 0.5
    assert not _familiar([0.4, 0.4, 0.7], 3, 0.25, recent)  # mean 0.5, not below


def test_restarts_begin_episodes_at_stored_states_and_resume_to_the_same_buffer(tmp_path, monkeypatch,
                                                                                signals_restored):  # noqa: F811
    cfg = tiny_config(**{"explore.restart_prob": 1.0, "explore.restart_pool": 16, "explore.episode_steps": 50})
    reference, summary = explore("cheetah", cfg, progress=False, device="cpu")
    episodes = reference.episodes()
    assert summary["restarts"] > 0 and summary["episodes"] == len(episodes) == 12
    # every episode after the random-action phase (300 steps, six 50-step episodes) starts where an
    # earlier transition ended, not at a reset
    stored = reference.next_observations
    for ep in episodes[6:]:
        first = reference.observations[ep.start]
        assert np.any(np.all(np.isclose(stored[: ep.start], first, atol=1e-6), axis=1)), ep.start
    for ep in episodes[:6]:
        first = reference.observations[ep.start]
        assert not np.any(np.all(np.isclose(stored[: ep.start], first, atol=1e-6), axis=1))
    again = _killed_and_resumed(cfg, reference, tmp_path, monkeypatch)
    assert again["restarts"] == summary["restarts"]


def test_the_novelty_cut_shortens_episodes_whose_states_grew_familiar():
    base, _ = explore("cheetah", tiny_config(), progress=False, device="cpu")
    cut, summary = explore("cheetah", tiny_config(**{"explore.novelty_cut_steps": 10, "explore.novelty_cut_frac": 0.99}),
                           progress=False, device="cpu")
    assert summary["novelty_cuts"] > 0
    assert cut.num_episodes > base.num_episodes and len(cut) == len(base) == 600
    assert not cut.terminated.any()  # a cut is a truncation: HILP and psi bootstrap through it
    # the random-action phase is never cut (there is no novelty yardstick before the first update)
    assert np.array_equal(cut.observations[:300], base.observations[:300])


def test_restart_and_cut_settings_are_checked():
    with pytest.raises(ConfigError, match=r"explore.restart_prob must lie in"):
        PriorConfig().replace(**{"explore.restart_prob": 1.5})
    with pytest.raises(ConfigError, match="explore.novelty_cut_frac must lie strictly between"):
        PriorConfig().with_strings(["explore.novelty_cut_frac=1"])
    with pytest.raises(ConfigError, match="explore.restart_pool must be >= 1"):
        PriorConfig().replace(**{"explore.restart_pool": 0})
    # a prior made before these settings existed was made without them
    assert PriorConfig.from_dict({"seed": 3}).explore.restart_prob == 0.0


def test_restarts_in_an_env_whose_state_cannot_be_set_are_refused(monkeypatch):
    import forge.prior.exploration as exploration

    monkeypatch.setattr(exploration, "physics_state_of", lambda env: None)
    with pytest.raises(ForgeError, match="explore.restart_prob=0.5 starts episodes from stored simulator states.*"
                                         "use explore.restart_prob=0"):
        explore("cheetah", tiny_config(**{"explore.restart_prob": 0.5}), progress=False, device="cpu")


def test_forge_collect_records_a_prior_s_random_skills_for_a_skill_round(shipped_prior_dir, tmp_path):
    from typer.testing import CliRunner

    from forge.cli import build_app
    from forge.prior.expert import load_npz
    from forge.prior.skill_rollouts import random_skills

    z = random_skills(5, 50, seed=3)
    assert np.allclose(np.linalg.norm(z, axis=1), np.sqrt(50)) and np.array_equal(z, random_skills(5, 50, seed=3))
    out = tmp_path / "skills.npz"
    res = CliRunner().invoke(build_app(), ["collect", str(shipped_prior_dir), "--task", "cheetah-run", "--episodes", "2",
                                           "--out", str(out), "--seed", "4"])
    assert res.exit_code == 0, res.output
    assert "2 random-skill episode(s)" in " ".join(res.output.split())
    episodes = load_npz(out)
    assert len(episodes) == 2 and all(len(e.observations) == 1000 for e in episodes)
    assert not np.allclose(episodes[0].actions[:50], episodes[1].actions[:50])  # two skills, two behaviours


def test_the_alive_bonus_adds_to_the_novelty_of_every_step_that_does_not_end_in_a_fall(monkeypatch):
    from pathlib import Path

    from forge.prior.td3_explorer import TD3Explorer
    from forge.tasks import load_task_file

    load_task_file(Path(__file__).parents[1] / "examples" / "walker2d.py")  # a body that falls within ~20 steps
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    update = TD3Explorer.update

    def recording(self, obs, act, rew, nxt, not_done):
        seen.append((rew.numpy().copy(), not_done.numpy().copy()))
        return update(self, obs, act, rew, nxt, not_done)

    monkeypatch.setattr(TD3Explorer, "update", recording)
    firsts = []
    for bonus in (0.0, 2.0):
        seen.clear()
        explore("walker2d", tiny_config(**{"explore.steps": 340, "explore.alive_bonus": bonus}), progress=False,
                device="cpu")
        firsts.append(seen[0])
    (plain, nd), (with_bonus, nd_again) = firsts  # the first update: same batch, same novelty
    assert np.array_equal(nd, nd_again) and (nd == 0).any() and (nd == 1).any()
    np.testing.assert_allclose(with_bonus - plain, 2.0 * nd, atol=1e-6)
    with pytest.raises(ConfigError, match="explore.alive_bonus must be >= 0"):
        PriorConfig().replace(**{"explore.alive_bonus": -1.0})
    assert PriorConfig.from_dict({"seed": 3}).explore.alive_bonus == 0.0  # priors made before it had none


def test_task_termination_ends_the_humanoids_upright_exploration_episodes_where_its_locomotion_task_does():
    from forge.tasks import get_embodiment

    cfg = tiny_config(**{"explore.steps": 400, "explore.seed_steps": 400, "explore.episode_steps": 100,
                         "explore.hidden_dim": 16, "rnd.hidden": 16, "rnd.out": 8})
    lengths = {}
    for on in (0, 1):
        buf, _ = explore("humanoid", cfg.replace(**{"explore.task_termination": on}), progress=False, device="cpu")
        upright = buf.episodes()[0::2]  # episode 0, 2, ...: standing starts; 1, 3, ...: lying on its back
        lengths[on] = [e.length for e in upright]
        torso = np.asarray(buf.next_observations)[:, 0]
        if on:  # a fall ends the episode as a termination, where the torso leaves 1-2 m
            assert all(buf.terminated[e.stop - 1] and not 1.0 <= torso[e.stop - 1] <= 2.0 for e in upright)
            assert all(((1.0 <= torso[e.start : e.stop - 1]) & (torso[e.start : e.stop - 1] <= 2.0)).all() for e in upright)
        else:
            assert not buf.terminated.any()
        assert buf.episodes()[1].length == 100  # a supine start never ends on its height
    assert max(lengths[1]) < 100 and lengths[0][0] == 100  # random actions topple a standing humanoid fast
    emb = get_embodiment("humanoid")
    assert emb.make_task_terminating_explore_env(0).unwrapped._terminate_when_unhealthy
    assert not emb.make_explore_env(0).unwrapped._terminate_when_unhealthy
    with pytest.raises(ConfigError, match="explore.task_termination must be 0 or 1"):
        PriorConfig().replace(**{"explore.task_termination": 2})
    assert PriorConfig.from_dict({"seed": 3}).explore.task_termination == 0  # priors made before it had none
    # a body without the variant explores as before: the cheetah never terminates either way
    cheetah, _ = explore("cheetah", tiny_config(**{"explore.task_termination": 1}), progress=False, device="cpu")
    assert not cheetah.terminated.any()


def test_a_restart_begins_only_at_a_state_the_same_kind_of_env_made():
    """The humanoid explores upright (even episodes) and supine (odd): a restart into either must begin
    at a state of its own kind, since a supine state would end an upright episode at its first step."""
    cfg = tiny_config(**{"explore.restart_prob": 1.0, "explore.restart_pool": 64, "explore.episode_steps": 50,
                         "explore.task_termination": 1})
    buf, summary = explore("humanoid", cfg, progress=False, device="cpu")
    episodes = buf.episodes()
    assert summary["restarts"] > 0
    late = [(i, ep) for i, ep in enumerate(episodes) if ep.start >= cfg.explore.seed_steps]
    assert {i % 2 for i, _ in late} == {0, 1}  # restarts of both kinds were made
    for i, ep in late:
        first = buf.observations[ep.start]
        found = np.flatnonzero(np.all(buf.next_observations[: ep.start] == first, axis=1))
        assert len(found), i  # it began at a stored state ...
        owner = np.searchsorted([e.start for e in episodes], found, side="right") - 1
        assert set(owner % 2) == {i % 2}, i  # ... that an episode of its own kind made


def test_a_restart_begins_at_least_restart_margin_steps_before_its_episode_s_fall():
    """``explore.restart_margin`` keeps restarts away from the steps before a fall, counted within the
    state's own episode (an episode that was cut, not ended by a fall, is healthy to its last step)."""
    margin = 15
    cfg = tiny_config(**{"explore.restart_prob": 1.0, "explore.restart_pool": 64, "explore.episode_steps": 50,
                         "explore.task_termination": 1, "explore.restart_margin": margin})
    buf, summary = explore("humanoid", cfg, progress=False, device="cpu")
    episodes = buf.episodes()
    starts = np.asarray([e.start for e in episodes])
    last = np.asarray([e.stop - 1 for e in episodes])
    fell = buf.terminated[last]
    assert summary["restarts"] > 0 and fell.any()  # the humanoid falls, so the margin has work to do
    checked = 0
    for ep in episodes:
        if ep.start < cfg.explore.seed_steps:
            continue
        found = np.flatnonzero(np.all(buf.next_observations[: ep.start] == buf.observations[ep.start], axis=1))
        if not len(found):
            continue  # a reset: no stored state qualified
        owner = np.searchsorted(starts, found, side="right") - 1
        assert np.any(~fell[owner] | (last[owner] - found >= margin)), ep.start
        checked += 1
    assert checked > 0
    with pytest.raises(ConfigError, match="explore.restart_margin"):
        PriorConfig().replace(**{"explore.restart_margin": -1})
    assert PriorConfig.from_dict({"seed": 3}).explore.restart_margin == 10  # as priors before it were made


def test_restarts_from_the_oldest_state_extend_the_longest_run_and_resume_to_the_same_buffer(
        tmp_path, monkeypatch, signals_restored):  # noqa: F811
    """``explore.restart_pick="oldest"`` begins a restart at the stored state reached after the most steps
    since a reset. The cheetah never falls, so with 50-step episodes and a pool that covers the buffer
    the first restart continues one of the random-phase episodes (all as old) from its last state and
    every later one the episode before it: the run grows by 50 an episode."""
    cfg = tiny_config(**{"explore.restart_prob": 1.0, "explore.restart_pool": 4096, "explore.episode_steps": 50,
                         "explore.restart_pick": "oldest"})
    reference, summary = explore("cheetah", cfg, progress=False, device="cpu")
    episodes = reference.episodes()
    assert summary["episodes"] == 12 and summary["restarts"] == 6  # six random-phase episodes, then restarts
    ends = reference.next_observations[[ep.stop - 1 for ep in episodes[:6]]]
    assert np.all(ends == reference.observations[episodes[6].start], axis=1).any()
    for before, ep in zip(episodes[6:], episodes[7:]):
        assert np.array_equal(reference.observations[ep.start], reference.next_observations[before.stop - 1])
    assert summary["longest_run"] == 50 * 7  # the last random-phase episode and six continuations of it
    novel, _ = explore("cheetah", cfg.replace(**{"explore.restart_pick": "novel"}), progress=False, device="cpu")
    assert not np.array_equal(novel.observations, reference.observations)
    again = _killed_and_resumed(cfg, reference, tmp_path, monkeypatch)
    assert again["longest_run"] == summary["longest_run"]
    with pytest.raises(ConfigError, match="explore.restart_pick must be one of novel, oldest, got 'young'"):
        PriorConfig().replace(**{"explore.restart_pick": "young"})
    assert PriorConfig.from_dict({"seed": 3}).explore.restart_pick == "novel"  # as priors before it were made


def test_more_explorer_updates_per_step_train_the_explorer_and_not_the_novelty_model_more(tmp_path, monkeypatch,
                                                                                         signals_restored):  # noqa: F811
    from forge.prior.rnd import RND
    from forge.prior.td3_explorer import TD3Explorer

    def counted(cls, name):
        original = getattr(cls, name)
        calls = {"n": 0}

        def wrapper(self, *args):
            calls["n"] += 1
            return original(self, *args)
        monkeypatch.setattr(cls, name, wrapper)
        return calls

    runs = {}
    for per_step in (1, 3):
        agent, novelty = counted(TD3Explorer, "update"), counted(RND, "update")
        runs[per_step] = explore("cheetah", tiny_config(**{"explore.updates_per_step": per_step,
                                                           "explore.episode_steps": 50}), progress=False, device="cpu")[0]
        monkeypatch.undo()
        # the preset updates on every second step from the 300th (the last random one) to the 600th; the
        # explorer from the first step after the random phase
        assert novelty["n"] == 151 and agent["n"] == 150 * per_step
    first_learned = runs[1].episodes()[6].start  # episodes of 50 steps: the seventh starts at step 300
    assert np.array_equal(runs[1].actions[:first_learned], runs[3].actions[:first_learned])
    assert not np.array_equal(runs[1].actions, runs[3].actions)
    _killed_and_resumed(tiny_config(**{"explore.updates_per_step": 3, "explore.episode_steps": 50}), runs[3], tmp_path,
                        monkeypatch)
    with pytest.raises(ConfigError, match="updates_per_step"):
        tiny_config(**{"explore.updates_per_step": 0})
    assert PriorConfig.from_dict({"seed": 3}).explore.updates_per_step == 1  # as priors before it were made
