"""Coloured action noise (``explore.noise_beta``, ``adapt.noise_beta``): white noise is the generator
calls exploration always made, coloured noise correlates successive actions at the same spread, an
exploration under it resumes to the same buffer, the FORGE learner draws one sequence per training
episode, and the settings are checked."""

from __future__ import annotations

import numpy as np
import pytest

from forge.errors import ConfigError
from forge.prior import PriorConfig
from forge.prior.action_noise import UNIFORM_STD, EpisodeNoise
from forge.prior.exploration import explore

from test_prior_explore_mechanisms import _killed_and_resumed
from test_prior_resume import signals_restored, tiny_config  # noqa: F401


def lag_one_correlation(x: np.ndarray) -> float:
    """Mean over dimensions of the correlation between successive rows of ``x`` (steps × dims)."""
    x = (x - x.mean(0)) / x.std(0)
    return float((x[1:] * x[:-1]).mean())


def test_white_noise_makes_exactly_the_draws_exploration_always_made():
    noise, twin = EpisodeNoise(0.0, 4, np.random.default_rng(5), 1000), np.random.default_rng(5)
    unit = np.array([0.9, -0.2, 0.0, 0.5], np.float32)
    for _ in range(3):
        assert np.array_equal(noise.random_action(), twin.uniform(-1.0, 1.0, 4).astype(np.float32))
        assert np.array_equal(noise.perturb(unit, 0.2), np.clip(unit + twin.normal(0.0, 0.2, 4), -1, 1).astype(np.float32))
    assert noise.sequence is None  # nothing drawn ahead


@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_coloured_noise_correlates_successive_steps_at_the_spread_of_white_noise(beta):
    noise = EpisodeNoise(beta, 6, np.random.default_rng(0), 1000)
    random = np.stack([noise.random_action() for _ in range(1000)])
    assert np.all(np.abs(random) <= 1.0) and random.dtype == np.float32
    # the unclipped sequence has the uniform's standard deviation; clipping at ±1 takes a little off
    assert 0.8 * UNIFORM_STD < random.std() <= UNIFORM_STD * 1.05
    white = np.stack([EpisodeNoise(0.0, 6, np.random.default_rng(t), 1000).random_action() for t in range(1000)])
    assert abs(lag_one_correlation(white)) < 0.1
    assert lag_one_correlation(random) > (0.4 if beta == 1.0 else 0.9)
    noisy = np.stack([EpisodeNoise(beta, 6, np.random.default_rng(t), 1000).perturb(np.zeros(6), 0.2)
                      for t in range(400)])  # first draws of 400 sequences: independent, of spread 0.2
    assert 0.17 < noisy.std() < 0.23


def test_an_episode_longer_than_its_sequence_gets_a_fresh_one():
    noise = EpisodeNoise(1.0, 2, np.random.default_rng(1), 4)
    first = noise.sequence.copy()
    drawn = np.stack([noise.perturb(np.zeros(2), 0.1) for _ in range(10)]) / 0.1  # small enough not to clip
    assert np.allclose(drawn[:4].T, first, atol=1e-5) and not np.allclose(drawn[4:8].T, first, atol=0.1)


def test_coloured_exploration_moves_smoothly_and_resumes_to_the_same_buffer(tmp_path, monkeypatch,
                                                                           signals_restored):  # noqa: F811
    settings = {"explore.episode_steps": 50}
    white, _ = explore("cheetah", tiny_config(**settings), progress=False, device="cpu")
    cfg = tiny_config(**settings, **{"explore.noise_beta": 1.0})
    pink, _ = explore("cheetah", cfg, progress=False, device="cpu")
    # random phase (the first 300 steps, six episodes): pink actions follow each other, white ones do not
    for ep in pink.episodes()[:6]:
        assert lag_one_correlation(pink.actions[ep.start : ep.start + 50]) > 0.3
    assert abs(lag_one_correlation(white.actions[:300])) < 0.15
    # the explorer's phase: its noise is coloured too, so its actions differ from the white run's
    assert not np.allclose(pink.actions[300:], white.actions[300:])
    _killed_and_resumed(cfg, pink, tmp_path, monkeypatch)


def test_the_noise_colour_is_checked_and_older_priors_were_made_with_white_noise():
    for bad in (-0.5, 2.5):
        with pytest.raises(ConfigError, match=r"explore.noise_beta must lie in \[0, 2\]"):
            PriorConfig().replace(**{"explore.noise_beta": bad})
    assert PriorConfig().with_strings(["explore.noise_beta=1"]).explore.noise_beta == 1.0
    assert PriorConfig.from_dict({"seed": 3}).explore.noise_beta == 0.0


def test_the_learner_draws_one_coloured_sequence_per_training_episode(tiny_prior, monkeypatch):
    import dataclasses

    from helpers import forward_velocity_tuner

    from forge.adapt import AdaptConfig
    from forge.tasks import get_task
    from forge.tasks.builtin import make_cheetah_env

    task = dataclasses.replace(get_task("cheetah-run"), max_steps=100,
                               make_env=lambda render_mode=None, **kw: make_cheetah_env(render_mode, max_episode_steps=100, **kw))
    tuner = forward_velocity_tuner(tiny_prior, task, relabel_size=200, noise_beta=1.0, batch_size=32)
    drawn: list[np.ndarray] = []
    sample = EpisodeNoise.sample
    monkeypatch.setattr(EpisodeNoise, "sample", lambda self: drawn.append(sample(self)) or drawn[-1])
    tuner.train(250)
    monkeypatch.undo()
    assert len(drawn) == 250 and tuner._episode_noise.length == 100  # every action, episodes of 100 steps
    steps = np.stack(drawn)
    # within an episode successive draws follow each other; the three episodes have their own sequences
    assert all(lag_one_correlation(steps[k : k + 100]) > 0.3 for k in (0, 100))
    assert not np.allclose(steps[:50], steps[100:150])
    with pytest.raises(ConfigError, match=r"adapt.noise_beta must lie in \[0, 2\]"):
        AdaptConfig(noise_beta=3.0)
    assert forward_velocity_tuner(tiny_prior, task, relabel_size=200)._noise_rng is None  # white: torch's draws
