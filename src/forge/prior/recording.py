"""Reading every reward input of an embodiment after a step, and recording episodes of any policy.

A prior's buffer must hold what *every* task of its embodiment lets a reward read (the humanoid
buffer serves locomotion and standup alike), so the readers of all those tasks run after each step
and their outputs are merged by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np

from forge.errors import ForgeError
from forge.io import atomic_write_bytes
from forge.tasks import TaskSpec, embodiment_tasks
from forge.tasks.rollout import episode_steps
from forge.prior.buffer import ALIASES, EpisodeBuffer


def embodiment_field_shapes(tasks: Sequence[TaskSpec]) -> dict[str, tuple[int, ...]]:
    """name -> shape of every reward input of ``tasks`` (``observation``/``action`` included)."""
    shapes: dict[str, tuple[int, ...]] = {}
    for task in tasks:
        for spec in task.reward_inputs:
            if spec.name in shapes and shapes[spec.name] != tuple(spec.shape):
                raise ForgeError(
                    f"tasks of embodiment {task.embodiment!r} disagree on the shape of reward input {spec.name!r}; "
                    "rename one of them"
                )
            shapes[spec.name] = tuple(spec.shape)
    return shapes


class FieldReader:
    """Calls every task's ``read_reward_inputs`` once per step and keeps the stored (non-alias) fields."""

    def __init__(self, tasks: Sequence[TaskSpec]):
        self.tasks = list(tasks)
        self.shapes = {k: v for k, v in embodiment_field_shapes(self.tasks).items() if k not in ALIASES}
        # Tasks whose inputs are only observation/action need not be called at all.
        self._readers = [t.read_reward_inputs for t in self.tasks if set(t.reward_input_names) - set(ALIASES)]

    def __call__(self, env: gym.Env, obs: np.ndarray, action: np.ndarray, info: Mapping[str, Any]) -> dict[str, np.ndarray]:
        row: dict[str, np.ndarray] = {}
        for read in self._readers:
            for k, v in read(env, obs, action, info).items():
                if k in self.shapes:
                    row[k] = v
        return row


def stack_rows(rows: list[dict[str, np.ndarray]], shapes: Mapping[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    return {k: np.stack([np.asarray(r[k], np.float32).reshape(s) for r in rows]) for k, s in shapes.items() if rows and k in rows[0]}


def unit_action_scale(space: gym.spaces.Box) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-range) mapping policy actions in [-1, 1] to the env's action box."""
    low, high = np.asarray(space.low, np.float32), np.asarray(space.high, np.float32)
    return (high + low) / 2.0, (high - low) / 2.0


def record_episode(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    reader: FieldReader,
    seed: int | None,
) -> dict[str, Any]:
    """One episode of ``policy`` (which returns env-space actions), with every stored field."""
    o, a, n, term, trunc, rows = [], [], [], [], [], []
    for step in episode_steps(env, policy, seed):
        o.append(np.asarray(step.obs, np.float32))
        a.append(step.action)
        n.append(np.asarray(step.next_obs, np.float32))
        term.append(step.terminated)
        trunc.append(step.truncated)
        rows.append(reader(env, step.next_obs, step.action, step.info))
    return {
        "observations": np.stack(o), "actions": np.stack(a), "next_observations": np.stack(n),
        "terminated": np.asarray(term), "truncated": np.asarray(trunc), "fields": stack_rows(rows, reader.shapes),
    }


def buffer_to_npz_bytes(buffer: EpisodeBuffer) -> bytes:
    """The ``.npz`` layout :func:`forge.prior.expert.load_npz` reads: core arrays, ``episode_lengths``,
    and one ``field__NAME`` array per stored field (NaN where a value is missing)."""
    import io

    arrays: dict[str, np.ndarray] = {
        "observations": buffer.observations, "next_observations": buffer.next_observations,
        "actions": buffer.actions, "terminated": buffer.terminated, "truncated": buffer.truncated,
        "episode_lengths": np.asarray([e.length for e in buffer.episodes()], np.int64),
    }
    valid = buffer.valid
    for k, v in buffer.fields.items():
        if k in ALIASES:
            continue
        v = np.array(v, np.float32)
        v[~valid[k]] = np.nan
        arrays[f"field__{k}"] = v
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    return out.getvalue()


def collect_episodes(
    task: TaskSpec,
    policy: Callable[[np.ndarray], np.ndarray] | Sequence[Callable[[np.ndarray], np.ndarray]],
    episodes: int,
    seed: int,
    out: str | Path,
    source: str = "expert",
) -> Path:
    """Record ``episodes`` episodes of ``policy`` (observation -> env-space action) in ``task``'s env,
    with every reward input of the task's embodiment, and save them atomically as ``.npz`` at ``out``.

    ``policy`` may be a list of policies: episode ``i`` is then played by policy ``i mod len``. Reset
    seeds are ``seed, seed + 1, ...``. The file is what ``forge pretrain --expert FILE.npz`` takes.
    """
    if episodes < 1:
        raise ForgeError(f"episodes must be at least 1, got {episodes}")
    policies = list(policy) if isinstance(policy, Sequence) else [policy]
    if not policies:
        raise ForgeError("collect_episodes needs at least one policy")
    tasks = [t for t in embodiment_tasks(task.embodiment) if t.name != task.name] + [task]
    reader = FieldReader(tasks)
    env = task.make_env()
    try:
        buf = EpisodeBuffer(task.obs_dim, task.act_dim, reader.shapes)
        for i in range(episodes):
            ep = record_episode(env, policies[i % len(policies)], reader, seed + i)
            buf.add_episode(ep["observations"], ep["actions"], ep["next_observations"], ep["terminated"],
                            ep["truncated"], ep["fields"], source)
    finally:
        env.close()
    out = Path(out)
    if out.suffix != ".npz":
        out = out.with_suffix(".npz")
    atomic_write_bytes(out, buffer_to_npz_bytes(buf))
    return out
