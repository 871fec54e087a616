"""Coerce what ``compute_reward`` returned into a float and a dict of floats.

LLM code returns rewards as Python floats, NumPy scalars, 0-d arrays, one-element arrays and
booleans, and components in even more shapes. The learner needs one float per step and numeric
components, so everything numeric is accepted and converted; anything else is named in a clear
error (for the reward) or dropped with a warning (for a component, which only feeds statistics).
Non-finite values are handled in one place, :func:`clean_nonfinite`, so the per-step path and the
relabel path treat them alike.
"""

from __future__ import annotations

import logging
import numbers
from typing import Any, Mapping

import numpy as np

from forge.rewards.errors import RewardError, where

log = logging.getLogger("forge.rewards")

NONFINITE_POLICIES = ("clip", "raise")
SHAPE_HINT = "it must return `(reward, components)` with a number and a dict of named numbers"


def as_number(x: Any) -> float | None:
    """``x`` as a Python float, or None when it is not one real number."""
    t = type(x)
    if t is float:
        return x
    try:
        if t is int or t is bool:
            return float(x)
        if isinstance(x, (np.floating, np.integer, np.bool_)):
            return float(x)
        if isinstance(x, np.ndarray):
            if x.size == 1 and x.dtype.kind in "fiub":
                return float(x.reshape(-1)[0])
            return None
        if isinstance(x, numbers.Real):
            return float(x)
    except OverflowError:  # an int too large for a float
        return float("inf") if x > 0 else float("-inf")
    return None


def describe(x: Any) -> str:
    """A short name for a value's type, for error sentences."""
    if isinstance(x, np.ndarray):
        return f"an array of shape {tuple(x.shape)}"
    if x is None:
        return "None"
    name = type(x).__name__
    return f"an {name}" if name[:1] in "aeiou" else f"a {name}"


def split_output(out: Any, *, stage: str, row: int | None = None) -> tuple[Any, Mapping[Any, Any]]:
    """``(reward, components)`` from one call's return value, or a RewardError saying what it was."""
    at = where(stage, row)
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        if isinstance(out, (tuple, list)):
            count = f"{len(out)} value" + ("" if len(out) == 1 else "s")
            raise RewardError(f"compute_reward returned {count}{at}; {SHAPE_HINT}", stage=stage)
        raise RewardError(f"compute_reward returned {describe(out)}{at}; {SHAPE_HINT}", stage=stage)
    reward, comps = out
    if comps is None:
        comps = {}
    if not isinstance(comps, Mapping):
        raise RewardError(
            f"the components returned{at} are {describe(comps)}, not a dict; {SHAPE_HINT}", stage=stage
        )
    return reward, comps


def reward_number(reward: Any, *, stage: str, row: int | None = None) -> float:
    value = as_number(reward)
    if value is None:
        raise RewardError(
            f"the reward returned{where(stage, row)} is {describe(reward)}, not a single number; {SHAPE_HINT}", stage=stage
        )
    return value


def component_numbers(comps: Mapping[Any, Any], skip: frozenset[str] | set[str] = frozenset()) -> tuple[dict[str, float], list[str]]:
    """Numeric components as floats, and the names of those that were not numeric."""
    out: dict[str, float] = {}
    bad: list[str] = []
    for key, value in comps.items():
        name = str(key)
        if name in skip:
            continue
        number = as_number(value)
        if number is None:
            bad.append(name)
        else:
            out[name] = number
    return out, bad


def clean_nonfinite(values: np.ndarray, bound: float) -> int:
    """Replace NaN by 0 and ±inf by ±bound in place; return how many values were replaced."""
    finite = np.isfinite(values)
    if finite.all():
        return 0
    bad = ~finite
    count = int(bad.sum())
    values[np.isnan(values)] = 0.0
    values[np.isposinf(values)] = bound
    values[np.isneginf(values)] = -bound
    return count


def clean_scalar(value: float, bound: float) -> float:
    if value != value:
        return 0.0
    if value == float("inf"):
        return bound
    if value == float("-inf"):
        return -bound
    return value
