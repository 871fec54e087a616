"""Keeping the best networks: episode-start copies scored by the fitness of the training episodes that
followed them (an earlier copy is returned only when it scored strictly above the last window), or by
deterministic probes of the copies themselves (the best probed copy is returned)."""

from __future__ import annotations

import copy
import dataclasses
from typing import Any, Callable

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.finetune import SFFineTuner
from forge.adapt.policy import skill_policy
from forge.adapt.keep_best import KeepBest, ProbingKeepBest
from forge.errors import ConfigError
from forge.tasks import get_task
from forge.tasks.builtin import make_cheetah_env

from helpers import forward_velocity_tuner as _tuner

EPISODE = 50


def _keeper(window: int, fitness: list[float]) -> KeepBest:
    """A keeper fed one episode per fitness; each copy is named by the env steps it was taken at."""
    now = {"steps": 0}
    keeper = KeepBest(window, lambda: f"networks@{now['steps']}")
    for episode, value in enumerate(fitness):
        now["steps"] = episode * EPISODE
        keeper.episode_started(now["steps"])
        keeper.episode_ended(value)
    return keeper


def test_windows_are_scored_by_the_mean_of_their_episodes():
    keeper = _keeper(2, [1.0, 5.0, 5.0, 1.0])
    assert keeper.scores == [{"env_steps": 0, "score": 3.0}, {"env_steps": 50, "score": 5.0},
                             {"env_steps": 100, "score": 3.0}]
    kept = keeper.choice()
    assert kept is not None and kept.env_steps == 50 and kept.state == "networks@50"
    assert keeper.summary(kept) == {"window": 2, "scores": keeper.scores, "kept_from_env_steps": 50,
                                    "kept_score": 5.0, "last_score": 3.0}


@pytest.mark.parametrize("fitness", [[1.0, 2.0, 3.0], [3.0, 3.0, 3.0], [0.0], []])
def test_the_final_networks_stay_unless_an_earlier_window_scored_strictly_higher(fitness):
    keeper = _keeper(1, fitness)
    assert keeper.choice() is None
    assert keeper.summary(None)["kept_from_env_steps"] is None


def test_a_window_longer_than_the_run_compares_nothing():
    keeper = _keeper(3, [9.0, 0.0])
    assert keeper.scores == [] and keeper.choice() is None
    with pytest.raises(ValueError, match="at least one episode"):
        KeepBest(0, lambda: None)


def test_probes_copy_the_networks_only_at_their_own_episodes():
    now = {"steps": 0}
    keeper = ProbingKeepBest(2, 140, lambda: f"networks@{now['steps']}")
    probing = []
    # episodes of 50 steps: probes begin at 0 and at the first episode start at or after 140, 280, ...
    for episode, value in enumerate([4.0, 2.0, 9.0, 9.0, 1.0, 5.0, 9.0, 0.0]):
        now["steps"] = episode * EPISODE
        keeper.episode_started(now["steps"])
        probing.append(None if keeper.probing is None else keeper.probing.state)
        keeper.episode_ended(value)
    assert probing == ["networks@0", "networks@0", None, "networks@150", "networks@150", None,
                       "networks@300", "networks@300"]
    assert keeper.scores == [{"env_steps": 0, "score": 3.0}, {"env_steps": 150, "score": 5.0},
                             {"env_steps": 300, "score": 4.5}]
    kept = keeper.choice()
    assert kept is not None and kept.state == "networks@150"
    assert keeper.summary(kept)["probe_every"] == 140 and keeper.summary(kept)["last_score"] == 4.5
    with pytest.raises(ValueError, match="at least one env step apart"):
        ProbingKeepBest(1, 0, lambda: None)
    with pytest.raises(ValueError, match="0 \\(whole episodes\\) or more"):
        ProbingKeepBest(1, 10, lambda: None, steps=-1)


def test_a_probe_part_scores_its_copy_and_the_best_probed_copy_is_returned_even_when_newest():
    keeper = ProbingKeepBest(1, 100, lambda: "copy", steps=30)
    keeper.episode_started(0)
    assert keeper.acting and not keeper.part_done(29) and keeper.part_done(30)
    keeper.probe_part_ended(2.0)  # the loop scores the first 30 steps, then acts with noise
    assert not keeper.acting and not keeper.part_done(30) and keeper.probing is None
    keeper.episode_ended(9.0)  # the rest of the episode is not the probe's
    keeper.episode_started(50)
    assert not keeper.acting
    keeper.episode_ended(9.0)
    keeper.episode_started(100)
    keeper.episode_ended(2.0)  # an episode shorter than the probe part: the whole episode scores it
    assert keeper.scores == [{"env_steps": 0, "score": 2.0}, {"env_steps": 100, "score": 2.0}]
    assert keeper.choice().env_steps == 100  # equal scores: the newest, which trained longer
    assert keeper.summary(keeper.choice())["probe_steps"] == 30


def _probed(keeper: ProbingKeepBest, scores: list[float]) -> None:
    """One whole-episode probe per score, every ``keeper.every`` env steps from 0 (window 1)."""
    for i, score in enumerate(scores):
        keeper.episode_started(i * keeper.every)
        keeper.episode_ended(score)


def test_a_margin_holds_the_start_until_a_copy_beats_it_by_more_than_the_margin():
    scores = [0.047, 0.050, 0.056, 0.070, 0.075]
    plain = ProbingKeepBest(1, 100, lambda: None)
    _probed(plain, scores)
    assert plain.choice().env_steps == 400  # without a margin the best score wins, however close

    held = ProbingKeepBest(1, 100, lambda: None, margin=0.01)
    _probed(held, scores[:3])
    assert held.choice().env_steps == 0 and held.best_score == 0.047  # 0.050 and 0.056 are within 0.01
    held.episode_started(300)
    held.episode_ended(0.070)  # 0.023 above the start: it takes the start's place
    assert held.choice().env_steps == 300
    held.episode_started(400)
    held.episode_ended(0.075)  # 0.005 above the copy held now, not above it by the margin
    assert held.choice().env_steps == 300 and held.summary(held.choice())["margin"] == 0.01
    assert held.summary(held.choice())["kept_score"] == 0.070 and held.summary(held.choice())["last_score"] == 0.075
    assert "margin" not in plain.summary(plain.choice())
    with pytest.raises(ValueError, match="margin must be 0 or more"):
        ProbingKeepBest(1, 100, lambda: None, margin=-0.1)


def test_a_margin_needs_a_probing_keeper_on_the_task():
    with pytest.raises(ConfigError, match="keep_best_margin must be 0 or more"):
        AdaptConfig(keep_best_margin=-1.0, keep_best_window=1, keep_best_probe_every=100)
    with pytest.raises(ConfigError, match="keep_best_margin needs a probing keeper"):
        AdaptConfig(keep_best_margin=0.01, keep_best_window=3)  # the noisy-window keeper has no probes
    preset = AdaptConfig.from_preset("cpu", keep_best_margin=0.01)
    falls = preset.for_task(get_task("humanoid-locomotion"))  # the preset's probing keeper, with the margin
    assert (falls.keep_best_probe_every, falls.keep_best_margin) == (1000, 0.01)
    with pytest.raises(ConfigError, match="'cheetah-run' cannot fall"):
        preset.for_task(get_task("cheetah-run"))
    with pytest.raises(ConfigError, match="the keeper set here does not probe"):
        AdaptConfig.from_preset("cpu", keep_best_margin=0.01, keep_best_window=3).for_task(
            get_task("humanoid-locomotion"))
    own = AdaptConfig.from_preset("cpu", keep_best_margin=0.01, keep_best_window=1, keep_best_probe_every=500)
    assert own.for_task(get_task("cheetah-run")) is own


def _short_cheetah(scripted: list[float] | None = None, **fields: Any):
    """cheetah-run cut to 50-step episodes, whose fitness is read from a script, one value per episode
    (None: the task's own fitness); ``fields`` replace more of the task (``ends_on_fall=True``)."""
    task = get_task("cheetah-run")

    def make_env(render_mode=None, **kwargs):
        return make_cheetah_env(render_mode, max_episode_steps=EPISODE, **kwargs)

    if scripted is not None:
        values = iter(scripted)
        fields["episode_fitness"] = lambda signals: next(values)
    return dataclasses.replace(task, make_env=make_env, **fields)


def _state(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_a_start_that_scored_best_is_what_the_fine_tuning_returns(tiny_prior):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah([5.0, 1.0, 1.0, 1.0]), keep_best_window=1)
    start_actor, start_sf, start_z = _state(tuner.actor), _state(tuner.sf), tuner.fit.z_hat.clone()
    obs = tiny_prior.buffer.observations[7]
    start_action = tuner.policy()(obs)
    seen = {}

    def midway(n: int) -> None:  # what a learning curve scores at 3 episodes: already the start's copy
        seen["steps"] = seen.get("steps", 0) + n
        if seen["steps"] == 3 * EPISODE + 10:
            seen["returned"], seen["current"] = tuner.returned_policy()(obs), tuner.policy()(obs)

    out = tuner.train(4 * EPISODE, midway)
    assert (seen["returned"] == start_action).all() and not (seen["current"] == start_action).all()
    assert (tuner.policy()(obs) == start_action).all() and (tuner.returned_policy()(obs) == start_action).all()
    assert [e["fitness"] for e in out.metrics["episodes"]] == [5.0, 1.0, 1.0, 1.0]
    assert out.metrics["keep_best"]["kept_from_env_steps"] == 0
    assert out.metrics["keep_best"]["kept_score"] == 5.0 and out.metrics["keep_best"]["last_score"] == 1.0
    assert all(torch.equal(a, b) for a, b in zip(start_actor, out.actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(start_sf, out.sf.parameters()))
    assert torch.equal(out.fit.z_hat, start_z) and out.fit is tuner.fit


def test_keeping_the_best_changes_nothing_while_the_last_window_leads(tiny_prior):
    torch.set_num_threads(1)
    plain = _tuner(tiny_prior, _short_cheetah([]), refit_every=60)
    plain_out = plain.train(4 * EPISODE)
    keeping = _tuner(tiny_prior, _short_cheetah([1.0, 2.0, 3.0, 4.0]), keep_best_window=1, refit_every=60)
    start = _state(keeping.actor)
    out = keeping.train(4 * EPISODE)
    assert out.metrics["keep_best"]["kept_from_env_steps"] is None
    assert [s["env_steps"] for s in out.metrics["keep_best"]["scores"]] == [0, 50, 100, 150]
    # the same learning, step for step: the keeper only reads signals and copies networks
    assert all(torch.equal(a, b) for a, b in zip(plain_out.actor.parameters(), out.actor.parameters()))
    assert torch.equal(plain_out.fit.z, out.fit.z)
    assert not all(torch.equal(a, b) for a, b in zip(start, out.actor.parameters()))
    assert "keep_best" not in plain_out.metrics and "fitness" not in plain_out.metrics["episodes"][0]


def test_a_middle_copy_carries_the_skill_refitted_before_its_episode(tiny_prior):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah([0.0, 0.0, 9.0, 0.0, 0.0]), keep_best_window=1, refit_every=EPISODE)
    out = tuner.train(5 * EPISODE)
    fits = {f["env_steps"]: f for f in out.metrics["skill_fits"]}
    assert out.metrics["keep_best"]["kept_from_env_steps"] == 100
    assert out.fit.count == fits[100]["rows"]  # the skill of the refit at step 100, not the last one (200)
    assert max(fits) == 200 and fits[200]["rows"] > fits[100]["rows"]


def test_the_window_is_checked():
    with pytest.raises(ConfigError, match="adapt.keep_best_window must be 0 or more"):
        AdaptConfig(keep_best_window=-1)


def _log_env_calls(tuner: SFFineTuner, method: str, record: Callable[[tuple, Any], Any]) -> list:
    """What ``record(args, result)`` makes of every call of the tuner's env ``method``, in order."""
    log = []
    make_env = tuner.task.make_env

    def recording_env(*args, **kwargs):
        env = make_env(*args, **kwargs)
        original = getattr(env, method)

        def logged(*a, **kw):
            result = original(*a, **kw)
            log.append(record(a, result))
            return result

        setattr(env, method, logged)
        return env

    tuner.task = dataclasses.replace(tuner.task, make_env=recording_env)
    return log


def _record_actions(tuner: SFFineTuner) -> list:
    """Every action the tuner sends to its env, in order."""
    return _log_env_calls(tuner, "step", lambda args, result: args[0].copy())


def _record_resets(tuner: SFFineTuner) -> list:
    """The first observation of every reset the tuner's env makes, in order."""
    return _log_env_calls(tuner, "reset", lambda args, result: result[0].copy())


def _replay(policy, actions) -> list[bool]:
    """Whether each action is what ``policy`` does in the state the recorded actions led to."""
    env = make_cheetah_env(max_episode_steps=EPISODE)
    obs, _ = env.reset(seed=0)
    same = []
    for action in actions:
        same.append(bool((action == policy(obs)).all()))
        obs, *_ = env.step(action)
    return same


def test_a_probe_part_acts_deterministically_then_hands_over_to_noise(tiny_prior):
    torch.set_num_threads(1)
    # fitness is read at each probe part's end and at every episode's end, in that order
    tuner = _tuner(tiny_prior, _short_cheetah([1.0, 7.0, 7.0, 3.0, 7.0, 7.0]), keep_best_window=1,
                   keep_best_probe_every=2 * EPISODE, keep_best_probe_steps=20)
    start_policy = skill_policy(copy.deepcopy(tuner.actor), tuner.fit.z_hat.clone(), tuner.task)
    actions = _record_actions(tuner)
    out = tuner.train(4 * EPISODE)
    assert [(s["env_steps"], s["score"]) for s in out.metrics["keep_best"]["scores"]] == [(0, 1.0), (100, 3.0)]
    assert out.metrics["keep_best"]["kept_from_env_steps"] == 100
    same = _replay(start_policy, actions[:EPISODE])
    assert all(same[:20]) and not any(same[20:])


def test_probe_episodes_act_with_the_frozen_copy_and_no_noise(tiny_prior):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah([1.0, 3.0, 2.0, 0.0, 0.0]), keep_best_window=1,
                   keep_best_probe_every=2 * EPISODE, refit_every=EPISODE)
    start_policy = skill_policy(copy.deepcopy(tuner.actor), tuner.fit.z_hat.clone(), tuner.task)
    env_actions = _record_actions(tuner)
    out = tuner.train(5 * EPISODE)
    keep = out.metrics["keep_best"]
    # probes at 0 (the start), then from the first episode at or after 100 and 200: one episode each
    assert [s["env_steps"] for s in keep["scores"]] == [0, 100, 200] and keep["probe_every"] == 2 * EPISODE
    assert [s["score"] for s in keep["scores"]] == [1.0, 2.0, 0.0]
    assert keep["kept_from_env_steps"] == 100  # scored 2.0, above the newest probe's 0.0
    # the first episode is the starting policy, step for step, without exploration noise
    assert all(_replay(start_policy, env_actions[:EPISODE]))
    # the noisy episode between the probes does not act deterministically
    assert any(not (a == b).all() for a, b in zip(env_actions[EPISODE:2 * EPISODE], env_actions[:EPISODE]))


@pytest.mark.parametrize("same_starts", [False, True])
def test_same_start_probes_restart_from_the_first_probe_state_and_leave_the_training_starts_alone(
        tiny_prior, same_starts):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah([0.0] * 4), keep_best_window=1, keep_best_probe_every=2 * EPISODE,
                   keep_best_probe_same_starts=same_starts)
    starts = _record_resets(tuner)
    tuner.train(4 * EPISODE)
    assert not any((starts[0] == s).all() for s in starts[1:3])  # episodes 1 and 2 begin elsewhere
    if not same_starts:  # probes at episodes 0 and 2, each from its own start (one reset after the last)
        assert len(starts) == 5
    else:  # episode 2, the second copy's probe, is restarted where the first copy's began ...
        assert len(starts) == 6 and (starts[3] == starts[0]).all()
        # ... and episode 3 begins where it would have without the restart
        plain = _tuner(tiny_prior, _short_cheetah([0.0] * 4), keep_best_window=1, keep_best_probe_every=2 * EPISODE)
        plain_starts = _record_resets(plain)
        plain.train(4 * EPISODE)
        assert (starts[4] == plain_starts[3]).all() and (starts[2] == plain_starts[2]).all()


def test_probing_needs_a_window_and_excludes_pose_probes():
    with pytest.raises(ConfigError, match="needs adapt.keep_best_window"):
        AdaptConfig(keep_best_probe_every=100)
    with pytest.raises(ConfigError, match="set one of them"):
        AdaptConfig(keep_best_probe_every=100, keep_best_window=1, pose_probe_every=100)
    with pytest.raises(ConfigError, match="keep_best_probe_same_starts needs adapt.keep_best_probe_every"):
        AdaptConfig(keep_best_probe_same_starts=True, keep_best_window=1)
    with pytest.raises(ConfigError, match="adapt.keep_best_probe_every must be 0 or more"):
        AdaptConfig(keep_best_probe_every=-1, keep_best_window=1)
    with pytest.raises(ConfigError, match="keep_best_probe_final needs"):
        AdaptConfig(keep_best_probe_final=True, keep_best_window=1, keep_best_probe_every=100)


def test_the_final_probe_cuts_the_running_episode_and_can_return_the_networks_of_the_end(tiny_prior):
    torch.set_num_threads(1)
    # reads: probe part of the start, episode ends at 50 and 100, the episode cut at 110, the final probe
    tuner = _tuner(tiny_prior, _short_cheetah([1.0, 0.0, 0.0, 0.0, 4.0]), keep_best_window=1,
                   keep_best_probe_every=1000, keep_best_probe_steps=20, keep_best_probe_final=True)
    out = tuner.train(130)
    keep = out.metrics["keep_best"]
    assert keep["final_probe_at"] == 110  # the budget less one 20-step probe part
    assert [(s["env_steps"], s["score"]) for s in keep["scores"]] == [(0, 1.0), (110, 4.0)]
    assert keep["kept_from_env_steps"] == 110
    assert [e["length"] for e in out.metrics["episodes"]] == [EPISODE, EPISODE, 10]
    without = _tuner(tiny_prior, _short_cheetah([1.0, 0.0, 0.0]), keep_best_window=1,
                     keep_best_probe_every=1000, keep_best_probe_steps=20)
    plain = without.train(130).metrics["keep_best"]
    assert [s["env_steps"] for s in plain["scores"]] == [0] and "final_probe_at" not in plain


def test_with_a_margin_the_fine_tuning_returns_its_start_over_a_copy_not_far_enough_ahead(tiny_prior):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah([1.0, 0.0, 0.0, 0.0, 4.0]), keep_best_window=1,
                   keep_best_probe_every=1000, keep_best_probe_steps=20, keep_best_probe_final=True,
                   keep_best_margin=3.5)
    start_actor, start_action = _state(tuner.actor), tuner.policy()(tiny_prior.buffer.observations[7])
    out = tuner.train(130)
    keep = out.metrics["keep_best"]
    assert [(s["env_steps"], s["score"]) for s in keep["scores"]] == [(0, 1.0), (110, 4.0)]  # as without it
    assert keep["kept_from_env_steps"] == 0 and keep["margin"] == 3.5  # 4.0 is 3.0 ahead: the start stays
    assert all(torch.equal(a, b) for a, b in zip(start_actor, out.actor.parameters()))
    assert (tuner.returned_policy()(tiny_prior.buffer.observations[7]) == start_action).all()


def test_the_final_probe_runs_its_parts_back_to_back_from_the_same_starts(tiny_prior):
    torch.set_num_threads(1)
    # window 2: the start's parts (episodes 1, 2), the cut at 90, the final parts (91-110 cut, 111-130)
    reads = [1.0, 0.0, 3.0, 0.0, 5.0, 0.0, 7.0]
    tuner = _tuner(tiny_prior, _short_cheetah(reads), keep_best_window=2, keep_best_probe_every=1000,
                   keep_best_probe_steps=20, keep_best_probe_final=True, keep_best_probe_same_starts=True)
    starts = _record_resets(tuner)
    out = tuner.train(130)
    keep = out.metrics["keep_best"]
    assert [(s["env_steps"], s["score"]) for s in keep["scores"]] == [(0, 2.0), (90, 6.0)]
    assert [e["length"] for e in out.metrics["episodes"]] == [EPISODE, 40, 20]
    # resets: the run's own (the first part's start), at 50 and the second part's restart, at the cut,
    # the final probe's first part restarted there, at 110 and its second part's restart
    assert len(starts) == 7
    assert (starts[4] == starts[0]).all() and (starts[6] == starts[2]).all() and not (starts[2] == starts[0]).all()


def test_a_final_probe_the_budget_cuts_short_is_scored_by_what_it_ran():
    now = {"steps": 0}
    keeper = ProbingKeepBest(2, 1000, lambda: f"networks@{now['steps']}", steps=20, final_at=60)
    keeper.episode_started(0)
    keeper.probe_part_ended(1.0)
    keeper.episode_ended(0.0)
    keeper.episode_started(50)  # the start's second part is under way at 60: no cut there
    assert not keeper.final_due(60)
    keeper.probe_part_ended(3.0)
    keeper.episode_ended(0.0)
    now["steps"] = 75
    keeper.episode_started(75)  # the final probe begins at the next episode start instead
    assert keeper.acting and keeper.final_started
    keeper.budget_ended(lambda: 8.0)
    assert keeper.scores == [{"env_steps": 0, "score": 2.0}, {"env_steps": 75, "score": 8.0}]
    assert keeper.choice().state == "networks@75"
    idle = ProbingKeepBest(1, 1000, lambda: None, steps=20)
    idle.episode_started(0)
    idle.budget_ended(lambda: 9.0)  # no final probe: a probe cut short scores nothing, as before
    assert idle.scores == []
