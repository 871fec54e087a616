"""Run a policy in a task's environment and keep what fitness and rewards need.

Every learner evaluates through :func:`evaluate`, so fitness is computed one way everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator

import gymnasium as gym
import numpy as np

from forge.tasks.holding import HOLD_MAX_RANGE, HOLD_WINDOW, holds_pose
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
    held_pose: tuple[bool, ...] = ()  # per episode, when evaluate() was given a pose_scale (forge.tasks.holding)

    def to_dict(self) -> dict:
        return {
            "fitness": self.fitness,
            "episode_fitness": list(self.episode_fitness),
            "mean_length": self.mean_length,
            "mean_env_return": self.mean_env_return,
            "held_pose": list(self.held_pose),
        }


def stack_steps(rows: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per-step dicts of one episode (reward inputs or signals) as arrays stacked along axis 0."""
    if not rows:
        return {}
    return {k: np.stack([np.asarray(r[k]) for r in rows]) for k in rows[0]}


@dataclass
class Step:
    """One env step: the observation acted on, the action, and what the env returned."""

    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict


def episode_steps(
    env: gym.Env, policy: Policy, seed: int | None = None, on_reset: Callable[[np.ndarray], None] | None = None
) -> Iterator[Step]:
    """Run one episode of ``policy`` until termination or truncation, yielding every step.

    The env reward is added to ``info`` as ``info["env_reward"]`` (reward readers may use it);
    ``on_reset`` sees the reset observation before the first step. Every recorder of episodes
    (evaluation, buffers, demonstrations) steps through this one loop.
    """
    obs, _ = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(obs)
    done = False
    while not done:
        action = np.asarray(policy(obs), dtype=np.float32)
        nxt, reward, terminated, truncated, info = env.step(action)
        step = Step(obs, action, nxt, float(reward), bool(terminated), bool(truncated), dict(info, env_reward=float(reward)))
        yield step
        obs, done = nxt, step.terminated or step.truncated


def run_episode(
    task: TaskSpec, env: gym.Env, policy: Policy, seed: int | None = None, record_frames: bool = False
) -> Episode:
    """One episode until termination or truncation. The env reward reaches readers as ``info["env_reward"]``."""
    observations, actions, rewards, inputs, signals, frames = [], [], [], [], [], []

    def reset(obs: np.ndarray) -> None:
        observations.append(np.asarray(obs))
        if record_frames:
            frames.append(env.render())

    last = None
    for step in episode_steps(env, policy, seed, on_reset=reset):
        observations.append(np.asarray(step.next_obs))
        actions.append(step.action)
        rewards.append(step.reward)
        inputs.append(task.read_reward_inputs(env, step.next_obs, step.action, step.info))
        signals.append(task.read_signals(env, step.next_obs, step.action, step.info))
        if record_frames:
            frames.append(env.render())
        last = step
    return Episode(
        observations=np.stack(observations).astype(np.float32),
        actions=np.stack(actions),
        env_rewards=np.asarray(rewards, dtype=np.float64),
        reward_inputs=stack_steps(inputs),
        signals=stack_steps(signals),
        terminated=bool(last and last.terminated),
        truncated=bool(last and last.truncated),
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


def evaluate(task: TaskSpec, policy: Policy, episodes: int | None = None, seed: int = 10_000,
             pose_scale: np.ndarray | None = None, hold_window: int = HOLD_WINDOW,
             hold_range: float = HOLD_MAX_RANGE) -> EvalResult:
    """Task fitness of a (deterministic) policy: the mean of per-episode fitness over eval episodes.

    With ``pose_scale`` (each observation entry's typical spread, e.g. a prior buffer's std) every
    episode is also judged for holding a pose (:func:`forge.tasks.holding.holds_pose`), which the
    fitness alone does not tell apart from a slow start."""
    eps = rollout(task, policy, task.eval_episodes if episodes is None else episodes, seed=seed)
    per_episode = tuple(task.fitness(e.signals) for e in eps)
    held = () if pose_scale is None else tuple(holds_pose(e.observations[1:], pose_scale, hold_window, hold_range)
                                               for e in eps)
    return EvalResult(
        fitness=float(np.mean(per_episode)),
        episode_fitness=per_episode,
        mean_length=float(np.mean([e.length for e in eps])),
        mean_env_return=float(np.mean([e.env_rewards.sum() for e in eps])),
        held_pose=held,
    )
