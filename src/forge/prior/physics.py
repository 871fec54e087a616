"""Saving and restoring a simulator's state, so exploration can start an episode where an earlier one was.

Only what the simulator needs to continue is kept: for a Gymnasium MuJoCo env its generalised
positions and velocities (``qpos``, ``qvel``), the state ``MujocoEnv.set_state`` takes back. An env
whose state cannot be set this way has no :class:`PhysicsState` and exploration refuses to restart
in it (a clear error, not a silent reset).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PhysicsState:
    """Reads and writes one MuJoCo env's (qpos, qvel) as one flat float64 vector of ``size`` numbers."""

    nq: int
    nv: int

    @property
    def size(self) -> int:
        return self.nq + self.nv

    def snapshot(self, env: Any) -> np.ndarray:
        data = env.unwrapped.data
        return np.concatenate([data.qpos, data.qvel]).astype(np.float64)

    def restore(self, env: Any, state: np.ndarray) -> None:
        env.unwrapped.set_state(np.asarray(state[: self.nq]), np.asarray(state[self.nq :]))


def physics_state_of(env: Any) -> PhysicsState | None:
    """The state accessor of ``env``, or None when it is not a MuJoCo env whose state can be set."""
    base = getattr(env, "unwrapped", env)
    data = getattr(base, "data", None)
    if data is None or not callable(getattr(base, "set_state", None)):
        return None
    qpos, qvel = getattr(data, "qpos", None), getattr(data, "qvel", None)
    if qpos is None or qvel is None:
        return None
    return PhysicsState(int(np.size(qpos)), int(np.size(qvel)))
