"""The hold-a-pose judgement: on hand-made episodes, on real evaluation episodes, and in fine-tuning."""

from __future__ import annotations

import numpy as np
import pytest

from forge.adapt import AdaptConfig
from forge.errors import ConfigError
from forge.tasks import evaluate, get_task
from forge.tasks.holding import holds_pose

SCALE = np.array([1.0, 10.0])  # the second entry spreads ten times wider in the prior's buffer


def walk(steps: np.ndarray) -> np.ndarray:
    return np.cumsum(steps, axis=0)


def test_a_long_episode_that_ends_still_holds_a_pose_and_a_moving_or_short_one_does_not():
    jitter = np.random.default_rng(0).uniform(-0.2, 0.2, size=(150, 2)) * [1.0, 10.0]  # within 0.4 std
    still = jitter + [3.0, 5.0]
    assert holds_pose(still, SCALE, window=100, max_range=1.0)
    assert not holds_pose(still[:60], SCALE, window=100, max_range=1.0)  # a fall, not a pose
    moving = walk(np.tile([0.05, 0.0], (150, 1)))  # 5 std in the last 100 steps
    assert not holds_pose(moving, SCALE, window=100, max_range=1.0)
    # only the end counts: moving first, then still for the last 100 steps
    assert holds_pose(np.concatenate([moving, still]), SCALE, window=100, max_range=1.0)
    # the spread matters: 6 units on the wide entry are 0.6 std, on the narrow one 6 std
    assert holds_pose(np.c_[np.zeros(120), np.linspace(0, 6, 120)], SCALE, 100, 1.0)
    assert not holds_pose(np.c_[np.linspace(0, 6, 120), np.zeros(120)], SCALE, 100, 1.0)


def test_evaluation_reports_a_body_that_lies_still_and_not_one_that_moves():
    task = get_task("cheetah-run")
    scale = np.ones(task.obs_dim)
    limp = evaluate(task, lambda obs: np.zeros(task.act_dim, np.float32), episodes=1, pose_scale=scale)
    assert limp.held_pose == (True,) and limp.to_dict()["held_pose"] == [True]
    t = {"k": 0}

    def pump(obs):
        t["k"] += 1
        return np.full(task.act_dim, np.sin(t["k"] / 3.0), np.float32)

    assert evaluate(task, pump, episodes=1, pose_scale=scale).held_pose == (False,)
    assert evaluate(task, pump, episodes=1).held_pose == ()  # no yardstick, no judgement


def test_hold_settings_are_checked():
    assert (AdaptConfig().hold_window, AdaptConfig().hold_range) == (100, 1.0)
    with pytest.raises(ConfigError, match="adapt.hold_window must be at least 2"):
        AdaptConfig(hold_window=1)
    with pytest.raises(ConfigError, match="adapt.hold_range must be positive"):
        AdaptConfig(hold_range=0.0)
