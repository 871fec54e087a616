"""Run a policy in a task's environment and keep what fitness and rewards need.

Every learner evaluates through :func:`evaluate`, so fitness is computed one way everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import gymnasium as gym
import numpy as np

from forge.tasks.spec import TaskSpec

Policy = Callable[[np.ndarray], np.ndarray]
"""observation -> action; deterministic for evaluation."""


@dataclass
class Episode:
    """One episode, per-step arrays stacked along axis 0 (length T)."""

    observations: np.ndarray  # (T + 1, obs_dim): the reset observation, then one per step
    actions: np.ndarray  # (T, act_dim)
    env_rewards: np.ndarray  # (T,)
    reward_inputs: dict[str, np.ndarray]  # name -> (T, *shape)
    signals: dict[str, np.ndarray]  # name -> (T, ...)
    terminated: bool
    truncated: bool
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


@dataclass(frozen=True)
class EvalResult:
    fitness: float  # mean over episodes
    episode_fitness: tuple[float, ...]
    mean_length: float
    mean_env_return: float

    def to_dict(self) -> dict:
        return {
            "fitness": self.fitness,
            "episode_fitness": list(self.episode_fitness),
            "mean_length": self.mean_length,
            "mean_env_return": self.mean_env_return,
        }


def _stack(rows: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not rows:
        return {}
    return {k: np.stack([np.asarray(r[k]) for r in rows]) for k in rows[0]}


def run_episode(
    task: TaskSpec, env: gym.Env, policy: Policy, seed: int | None = None, record_frames: bool = False
) -> Episode:
    """One episode until termination or truncation. The env reward reaches readers as ``info["env_reward"]``."""
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards, inputs, signals, frames = [np.asarray(obs)], [], [], [], [], []
    if record_frames:
        frames.append(env.render())
    terminated = truncated = False
    while not (terminated or truncated):
        action = np.asarray(policy(obs), dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        info = dict(info, env_reward=float(reward))
        observations.append(np.asarray(obs))
        actions.append(action)
        rewards.append(float(reward))
        inputs.append(task.read_reward_inputs(env, obs, action, info))
        signals.append(task.read_signals(env, obs, action, info))
        if record_frames:
            frames.append(env.render())
    return Episode(
        observations=np.stack(observations).astype(np.float32),
        actions=np.stack(actions),
        env_rewards=np.asarray(rewards, dtype=np.float64),
        reward_inputs=_stack(inputs),
        signals=_stack(signals),
        terminated=bool(terminated),
        truncated=bool(truncated),
        frames=frames,
    )


def rollout(
    task: TaskSpec,
    policy: Policy,
    episodes: int,
    seed: int = 0,
    env: gym.Env | None = None,
    record_frames: bool = False,
) -> list[Episode]:
    """``episodes`` episodes with reset seeds ``seed, seed + 1, ...`` (so results are reproducible)."""
    own_env = env is None
    env = env if env is not None else task.make_env(render_mode="rgb_array" if record_frames else None)
    try:
        return [run_episode(task, env, policy, seed + i, record_frames) for i in range(episodes)]
    finally:
        if own_env:
            env.close()


def evaluate(task: TaskSpec, policy: Policy, episodes: int | None = None, seed: int = 10_000) -> EvalResult:
    """Task fitness of a (deterministic) policy: the mean of per-episode fitness over eval episodes."""
    eps = rollout(task, policy, task.eval_episodes if episodes is None else episodes, seed=seed)
    per_episode = tuple(task.fitness(e.signals) for e in eps)
    return EvalResult(
        fitness=float(np.mean(per_episode)),
        episode_fitness=per_episode,
        mean_length=float(np.mean([e.length for e in eps])),
        mean_env_return=float(np.mean([e.env_rewards.sum() for e in eps])),
    )
