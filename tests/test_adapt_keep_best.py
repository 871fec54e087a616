"""Keeping the best networks: episode-start copies scored by the fitness of the training episodes that
followed them; an earlier copy is returned only when it scored strictly above the last window."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.finetune import SFFineTuner
from forge.adapt.keep_best import KeepBest
from forge.adapt.reward_env import CandidateReward
from forge.errors import ConfigError
from forge.rewards import RewardProgram
from forge.tasks import get_task
from forge.tasks.builtin import make_cheetah_env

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


def _short_cheetah(scripted: list[float]):
    """cheetah-run cut to 50-step episodes, whose fitness is read from a script, one value per episode."""
    task = get_task("cheetah-run")
    values = iter(scripted)

    def make_env(render_mode=None, **kwargs):
        return make_cheetah_env(render_mode, max_episode_steps=EPISODE, **kwargs)

    return dataclasses.replace(task, make_env=make_env, episode_fitness=lambda signals: next(values))


def _tuner(prior, task, **settings) -> SFFineTuner:
    program = RewardProgram.from_source((task.starter_dir / "forward_velocity.py").read_text(), task)
    config = AdaptConfig.from_preset("cpu", relabel_size=2000, **settings)
    return SFFineTuner(prior, task, CandidateReward(task, program), config, seed=0)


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
