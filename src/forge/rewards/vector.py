"""The batched path: one call of ``compute_reward`` over a whole batch, trusted only once checked.

A reward written for one step often works unchanged on arrays with an extra axis, and then one call
replaces 100k. Two layouts are tried:

* ``leading``: each input as ``(N, *shape)``, the layout of the buffer. Programs written with
  ``obs[..., 22]`` or ``np.sum(x, axis=-1)`` vectorise this way.
* ``trailing``: each input as ``(*shape, N)``. Programs written for one step with ``obs[22]``,
  ``obs[28:45]`` and element-wise maths (the usual LLM style) vectorise this way, because indexing
  the first axis now picks features, not rows.

A layout is accepted only when its output has the right shapes and agrees with per-row calls on a
spread of rows; otherwise the caller falls back to per-row evaluation. Failures are silent by
design: a program that does not vectorise is not wrong.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

LAYOUTS = ("leading", "trailing")
PROBE_ROWS = 61
"""Rows the layout is first tried on: small, so a layout that blows up quadratically fails cheaply,
and prime, so it rarely equals a feature dimension by accident."""
CHECK_ROWS = 9
"""Rows of the full batch re-checked against per-row calls after the full batched call."""
RTOL, ATOL = 1e-4, 1e-5


@dataclass
class BatchOutput:
    rewards: np.ndarray  # float64 (N,)
    components: dict[str, np.ndarray]  # float64 (N,) each


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view, so a program cannot write into a buffer it is relabeling."""
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


def arrange(arrays: Sequence[np.ndarray], layout: str) -> list[np.ndarray]:
    if layout == "leading":
        return list(arrays)
    return [np.moveaxis(a, 0, -1) if a.ndim > 1 else a for a in arrays]


def layouts_for(arrays: Sequence[np.ndarray]) -> tuple[str, ...]:
    """Both layouts, or just one when every input is a scalar per row (they coincide)."""
    return LAYOUTS if any(a.ndim > 1 for a in arrays) else LAYOUTS[:1]


def spread(n: int, k: int) -> np.ndarray:
    """``k`` row indices spread evenly over ``n`` rows, first and last included."""
    return np.unique(np.linspace(0, n - 1, min(n, k)).round().astype(np.int64))


def _values(x: Any, n: int) -> np.ndarray | None:
    try:
        arr = np.asarray(x)
    except Exception:
        return None
    if arr.dtype.kind not in "fiub":
        return None
    if arr.shape == ():
        return np.full(n, float(arr), dtype=np.float64)
    if arr.shape == (n, 1):
        arr = arr.reshape(n)
    if arr.shape != (n,):
        return None
    return arr.astype(np.float64)


def call_batched(
    fn: Callable[..., Any], arrays: Sequence[np.ndarray], n: int, layout: str, skip: frozenset[str] | set[str]
) -> BatchOutput | None:
    """One call over ``n`` rows in ``layout``; None when it raises or returns the wrong shapes."""
    try:
        out = fn(*arrange(arrays, layout))
    except Exception:
        return None
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return None
    reward, comps = out
    if comps is None:
        comps = {}
    if not isinstance(comps, Mapping):
        return None
    rewards = _values(reward, n)
    if rewards is None:
        return None
    components: dict[str, np.ndarray] = {}
    for key, value in comps.items():
        name = str(key)
        if name in skip:
            continue
        arr = _values(value, n)
        if arr is None:
            return None
        components[name] = arr
    return BatchOutput(rewards, components)


def agrees(batched: BatchOutput, rows: np.ndarray, ref_rewards: np.ndarray, ref_components: Mapping[str, np.ndarray]) -> bool:
    """Do the batched values at ``rows`` match the per-row reference values?"""
    if not np.allclose(batched.rewards[rows], ref_rewards, rtol=RTOL, atol=ATOL, equal_nan=True):
        return False
    names = set(ref_components)
    if set(batched.components) != names:
        # components that are zero on every reference row may be absent per row (conditional keys)
        extra = set(batched.components) - names
        if names - set(batched.components):
            return False
        if any(np.any(batched.components[k][rows] != 0) for k in extra):
            return False
    for name in names:
        if not np.allclose(batched.components[name][rows], ref_components[name], rtol=RTOL, atol=ATOL, equal_nan=True):
            return False
    return True
