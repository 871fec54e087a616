"""Task fitness functions: pure functions of per-step simulator signals.

Fitness ranks individuals during evolution. It is computed from deterministic evaluation episodes and
never from the designer's reward, so selection cannot be gamed by reward shaping.
"""

from __future__ import annotations

import numpy as np

STANDING_HEIGHT_M = 1.4
DOOR_OPEN_RAD = 1.35


def locomotion_fitness(x_velocity: np.ndarray, horizon: int | None = None) -> float:
    """Mean forward velocity per step (m/s).

    By default the mean runs over the steps actually taken, so an episode that ends early is not
    penalised for ending. Pass ``horizon`` (e.g. the task's 1000 steps) to divide by the full
    horizon instead, which makes an early fall cost fitness.
    """
    v = np.asarray(x_velocity, dtype=np.float64).reshape(-1)
    if v.size == 0:
        return 0.0
    denominator = v.size if horizon is None else max(int(horizon), v.size)
    return float(v.sum() / denominator)


def torso_uprightness(quat_wxyz: np.ndarray, head_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """World z-component of the torso's head direction, per row: 1 upright, 0 lying, -1 upside down.

    ``head_axis`` is the direction from the torso towards the head in the torso's own frame. For
    ``Humanoid-v4`` it is +z, which gives the familiar 1 - 2(qx^2 + qy^2). ``HumanoidStandup-v4``
    builds the same body lying down, head along -x, so its identity pose is supine and the measure
    becomes 2(w*y - x*z).
    """
    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1, 4)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    # third row of the rotation matrix R(q): world z of each body axis
    row = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)
    return row @ np.asarray(head_axis, dtype=np.float64)


def standup_fitness(
    torso_z: np.ndarray,
    quat_wxyz: np.ndarray,
    window: int = 100,
    head_axis: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> float:
    """Height x uprightness over the last ``window`` steps (all steps if the episode is shorter).

    H = clip(mean torso z / 1.4, 0, 1); U = clip(mean uprightness, 0, 1), where uprightness is
    :func:`torso_uprightness` (with the default head axis exactly 1 - 2(qx^2 + qy^2)). The product
    needs both: tall but tilted, or upright but low, scores near 0.
    """
    z = np.asarray(torso_z, dtype=np.float64).reshape(-1)
    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1, 4)
    if z.size == 0:
        return 0.0
    if q.shape[0] != z.size:
        raise ValueError(f"torso_z has {z.size} steps but quat_wxyz has {q.shape[0]}")
    z, q = z[-window:], q[-window:]
    height = np.clip(z.mean() / STANDING_HEIGHT_M, 0.0, 1.0)
    upright = np.clip(np.mean(torso_uprightness(q, head_axis)), 0.0, 1.0)
    return float(height * upright)


def door_fitness(success_step: int | None) -> float:
    """-success_step/700 + 75/70 when the door opened after ``success_step`` env steps (from 1), else 0.

    Failures score exactly zero and successes are ranked by speed: opening at step 1 scores ~1.07,
    at step 400 ~0.50.
    """
    if success_step is None:
        return 0.0
    if success_step < 1:
        raise ValueError(f"success_step counts env steps from 1, got {success_step}")
    return float(-success_step / 700.0 + 75.0 / 70.0)


def first_success_step(hinge_angle: np.ndarray, threshold: float = DOOR_OPEN_RAD) -> int | None:
    """The 1-based step at which the door hinge first reaches ``threshold`` radians, or None."""
    hits = np.flatnonzero(np.asarray(hinge_angle, dtype=np.float64).reshape(-1) >= threshold)
    return int(hits[0]) + 1 if hits.size else None


def distance_travelled(signals: dict[str, np.ndarray]) -> float:
    """Metres the body moved along x from the first step of an episode to its last, over the whole
    horizon: a policy that dives forward and falls keeps only the distance it made, so unlike a mean
    velocity over the steps taken, a short life cannot score high. Needs the per-step signal
    ``x_position`` (:data:`X_POSITION_SIGNAL` reads it from MuJoCo locomotion envs' ``info``)."""
    x = np.asarray(signals["x_position"], dtype=np.float64)
    return float(x[-1] - x[0]) if len(x) else 0.0


X_POSITION_SIGNAL = {"x_position": lambda env, obs, action, info: float(info["x_position"])}
"""The ``signals`` of :func:`forge.tasks.gym_task` that :func:`distance_travelled` reads."""
