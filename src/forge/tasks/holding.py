"""Whether an episode "holds a pose": the body ends up standing, sitting or lying still instead of
moving, and so scores nothing on a task that asks it to go somewhere.

The test reads observations only, so it fits any body: an episode holds a pose when it lasted at
least ``window`` steps and, over its last ``window`` observations, no entry ranged over more than
``max_range`` of its typical spread (``scale``, e.g. the standard deviation in a prior's buffer).
Measured on Walker2d (benchmarks/RESULTS.md, "Holding a pose"): a deterministic fine-tuned policy
that stood for 1000 steps ranged over at most 0.45 std in its last 100 steps; walking, falling and
every noisy training episode ranged over 3.5 std or more.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

HOLD_WINDOW = 100
HOLD_MAX_RANGE = 1.0


def holds_pose(observations: np.ndarray, scale: np.ndarray, window: int = HOLD_WINDOW,
               max_range: float = HOLD_MAX_RANGE) -> bool:
    """``observations`` (T, obs_dim) of one episode, ``scale`` (obs_dim,) the spread to measure against."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[0] < window:
        return False
    last = obs[-window:]
    spread = (last.max(0) - last.min(0)) / np.maximum(np.asarray(scale, dtype=np.float64), 1e-6)
    return bool(spread.max() < max_range)


def describe_held_pose(held: Sequence[bool]) -> str:
    """The sentence a reward designer reads about a parent whose evaluation held a pose ("" when none
    did): the fitness alone cannot tell a policy that stopped from one that is slow to start."""
    n, k = len(held), sum(bool(h) for h in held)
    if not k:
        return ""
    which = "every one" if k == n else f"{k} of {n}"
    return (f"in {which} of its evaluation episodes the body stopped moving and held one still pose to the end "
            "(over the final steps no observation entry changed by more than its typical spread).")
