"""Real reward-input states for trials and checks, from seeded random-action rollouts.

A trial on made-up arrays (zeros, uniform noise) misses the failures that matter: a division by a
velocity that is exactly 0 at reset, a log of a height that real states never make negative, a
quaternion that is only unit-norm in real states. So trials use states the task's own environment
produced, read through the task's own ``read_reward_inputs``, exactly as training will.

Building a MuJoCo env and stepping it costs up to a second or two (humanoid), and every candidate
of a run is trialled on the same states, so results are cached in-process by ``(task, n, seed)``.
The cached arrays are read-only: callers share them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from forge.tasks.spec import TaskSpec

# (task name, n, seed, registry version) -> samples; registering or removing a task bumps the
# version, so a task re-registered under the same name is never served the old task's states
_CACHE: dict[tuple[str, int, int, int], dict[str, np.ndarray]] = {}
MAX_STEPS_PER_STATE = 64


def sample_reward_inputs(task: "TaskSpec", n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` states of every reward input of ``task``, each array shaped ``(n, *input.shape)``.

    States come from random-action episodes (reset seeds ``seed, seed + 1, ...``). For small ``n``
    only every 4th step is kept, so the samples spread over more of each episode than its first few
    steps.
    """
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    from forge.tasks.registry import registry_version

    key = (task.name, int(n), int(seed), registry_version())
    cached = _CACHE.get(key)
    if cached is not None:
        return dict(cached)
    stride = max(1, min(4, 4096 // n))
    specs = task.reward_inputs
    rows: dict[str, list[np.ndarray]] = {s.name: [] for s in specs}
    env = task.make_env()
    try:
        env.action_space.seed(seed)
        episode = 0
        env.reset(seed=seed)
        steps = 0
        taken = 0
        while taken < n:
            if steps > n * stride * MAX_STEPS_PER_STATE:
                raise RuntimeError(f"could not sample {n} states from {task.name}: the env keeps ending at once")
            action = env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            if steps % stride == 0 or terminated or truncated:
                values = task.read_reward_inputs(env, obs, action, dict(info, env_reward=float(reward)))
                for s in specs:
                    rows[s.name].append(np.asarray(values[s.name], dtype=np.float32).reshape(s.shape))
                taken += 1
            if terminated or truncated:
                episode += 1
                env.reset(seed=seed + episode)
    finally:
        env.close()
    out = {}
    for s in specs:
        arr = np.stack(rows[s.name]) if rows[s.name] else np.zeros((0, *s.shape), np.float32)
        arr.flags.writeable = False
        out[s.name] = arr
    _CACHE[key] = out
    return dict(out)


def clear_sample_cache() -> None:
    """Forget cached samples (tests use it to measure sampling itself)."""
    _CACHE.clear()
