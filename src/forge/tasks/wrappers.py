"""Environment wrappers that turn stock Gymnasium envs into the built-in tasks (README "Tasks")."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

STANDUP_RISEN_M = 0.35
STANDUP_FALL_M = 0.2


def standup_alive_bonus(torso_z: np.ndarray | float, scale: float = 5.0) -> np.ndarray:
    """Linear in torso height: 0 at z = 0.2 m, ``scale`` at z = 0.8 m, clipped outside. Batched."""
    return scale * np.clip((np.asarray(torso_z, dtype=np.float64) - 0.2) / 0.6, 0.0, 1.0)


class StandupWrapper(gym.Wrapper):
    """Humanoid standup from a supine start with a conditional fall termination and an alive bonus.

    Once the running peak torso height exceeds 0.35 m, dropping more than 0.2 m below that peak ends
    the episode: having risen, falling back is failure. The alive bonus (see
    :func:`standup_alive_bonus`) is added to the env reward when ``alive_bonus`` is true and always
    reported in ``info["alive_bonus"]``.
    """

    def __init__(self, env: gym.Env, alive_bonus: bool = True, bonus_scale: float = 5.0):
        super().__init__(env)
        self.alive_bonus = alive_bonus
        self.bonus_scale = bonus_scale
        self.peak_z = 0.0

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.peak_z = float(obs[0])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        z = float(obs[0])
        self.peak_z = max(self.peak_z, z)
        fell = self.peak_z > STANDUP_RISEN_M and z < self.peak_z - STANDUP_FALL_M
        bonus = float(standup_alive_bonus(z, self.bonus_scale))
        info = dict(info, alive_bonus=bonus, peak_torso_z=self.peak_z, fell=fell)
        if self.alive_bonus:
            reward = float(reward) + bonus
        return obs, reward, bool(terminated or fell), truncated, info


class TerminateOnSuccess(gym.Wrapper):
    """Ends the episode on the first step whose ``info["success"]`` is true (Adroit door opened)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, bool(terminated or info.get("success", False)), truncated, info
