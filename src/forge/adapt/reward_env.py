"""Apply a candidate reward program to a task environment, one step at a time.

Both learners use this: SB3 SAC sees it as an ordinary Gymnasium wrapper, and the FORGE fine-tuner
calls :meth:`CandidateReward.step_reward` directly. Training reward = program reward + the task's
env-level bonus (e.g. the standup alive bonus), computed from the same stored inputs that offline
relabeling uses.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from forge.tasks import TaskSpec


class CandidateReward:
    """Per-step reward of one program on one task, with per-episode component statistics."""

    def __init__(self, task: TaskSpec, program: Any, tracker: Any | None = None):
        self.task = task
        self.program = program
        self.tracker = tracker

    @property
    def input_keys(self) -> tuple[str, ...]:
        """The task inputs this reward reads (offline rows must have all of them)."""
        return tuple(self.program.input_keys)

    def step_reward(self, env: gym.Env, obs: np.ndarray, action: np.ndarray, info: Mapping[str, Any]) -> tuple[float, dict[str, np.ndarray]]:
        inputs = self.task.read_reward_inputs(env, obs, action, info)
        reward, components = self.program(inputs)
        if self.task.training_bonus is not None:
            batch = {k: np.asarray(v)[None] for k, v in inputs.items()}
            reward = float(reward) + float(self.task.training_bonus(batch)[0])
        if self.tracker is not None:
            self.tracker.add_step(components)
        return float(reward), inputs

    def end_episode(self) -> None:
        if self.tracker is not None:
            self.tracker.end_episode()

    def batch_reward(self, inputs: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Relabel stored transitions: the program's batched rewards plus the task bonus."""
        rewards, components = self.program.relabel(inputs)
        rewards = np.asarray(rewards, dtype=np.float32)
        if self.task.training_bonus is not None:
            rewards = rewards + np.asarray(self.task.training_bonus(inputs), dtype=np.float32)
        return rewards, components


class CandidateRewardWrapper(gym.Wrapper):
    """Replaces the env reward with the candidate's training reward; the env reward stays in ``info``."""

    def __init__(self, env: gym.Env, reward: CandidateReward):
        super().__init__(env)
        self.reward = reward

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, env_reward=float(env_reward))
        reward, _ = self.reward.step_reward(self.env, obs, np.asarray(action, dtype=np.float32), info)
        if terminated or truncated:
            self.reward.end_episode()
        return obs, reward, terminated, truncated, info
