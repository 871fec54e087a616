"""Per-row evaluation: call ``compute_reward`` once per transition, as fast as Python allows.

This is the fallback when a program cannot be vectorised (it branches with ``if`` on scalars, or
calls ``math`` functions), and for 100k relabeled transitions every microsecond of overhead per row
costs a tenth of a second. So the loop binds arguments positionally from pre-sliced lists of row
views, appends raw return values without inspecting them, and converts the collected rewards and
components to arrays in bulk afterwards; the careful per-value checks only run when the bulk
conversion fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from forge.rewards.errors import RewardError
from forge.rewards.outputs import as_number, reward_number, split_output
from forge.rewards.sandbox import user_error


@dataclass
class RowsResult:
    """Raw per-row results: float64 arrays, non-finite values still in place."""

    rewards: np.ndarray
    components: dict[str, np.ndarray]
    bad_component_values: int = 0
    """Component values that were not numbers and were replaced by 0 (the name is kept)."""
    names_seen: list[str] = field(default_factory=list)


def row_lists(arrays: Sequence[np.ndarray], start: int = 0, stop: int | None = None) -> list[list[Any]]:
    """Each array as a Python list of its rows (views for arrays, scalars for 1-D arrays).

    Building the lists once costs far less than indexing the arrays inside the loop.
    """
    return [list(a[start:stop]) for a in arrays]


def evaluate_rows(
    fn: Callable[..., Any],
    columns: Sequence[Sequence[Any]],
    *,
    filename: str,
    names: Sequence[str] = (),
    skip: frozenset[str] | set[str] = frozenset(),
    offset: int = 0,
    row_ids: Sequence[int] | None = None,
    stage: str = "runtime",
) -> RowsResult:
    """Call ``fn(*row)`` for every row of ``columns`` (one sequence per argument).

    ``names`` fixes the order of known components (new ones are appended); ``skip`` holds names to
    ignore (components dropped at trial as non-numeric). ``offset`` is added to row numbers in
    error messages so chunks evaluated in worker processes report rows of the whole batch;
    ``row_ids`` instead names each row explicitly (for a scattered subset of a batch).
    """
    if row_ids is not None:
        try:
            return evaluate_rows(fn, columns, filename=filename, names=names, skip=skip, stage=stage)
        except RewardError as exc:
            raise _renumber(exc, row_ids) from None
    rewards: list[Any] = []
    comps: list[Any] = []
    add_reward, add_comps = rewards.append, comps.append
    try:
        if len(columns) == 1:
            for a in columns[0]:
                out = fn(a)
                if type(out) is tuple and len(out) == 2:
                    add_reward(out[0])
                    add_comps(out[1])
                else:
                    r, c = split_output(out, stage=stage, row=offset + len(rewards))
                    add_reward(r)
                    add_comps(c)
        elif len(columns) == 2:
            for a, b in zip(columns[0], columns[1]):
                out = fn(a, b)
                if type(out) is tuple and len(out) == 2:
                    add_reward(out[0])
                    add_comps(out[1])
                else:
                    r, c = split_output(out, stage=stage, row=offset + len(rewards))
                    add_reward(r)
                    add_comps(c)
        else:
            for args in zip(*columns):
                out = fn(*args)
                if type(out) is tuple and len(out) == 2:
                    add_reward(out[0])
                    add_comps(out[1])
                else:
                    r, c = split_output(out, stage=stage, row=offset + len(rewards))
                    add_reward(r)
                    add_comps(c)
    except RewardError:
        raise
    except Exception as exc:
        raise user_error(exc, filename, "compute_reward failed", stage=stage, row=offset + len(rewards)) from None
    n = len(rewards)
    reward_array = _reward_array(rewards, stage=stage, offset=offset)
    comp_arrays, bad, seen = _component_arrays(comps, n, names, skip, stage=stage, offset=offset)
    return RowsResult(reward_array, comp_arrays, bad, seen)


def _renumber(exc: RewardError, row_ids: Sequence[int]) -> RewardError:
    """The same error with "row j" of a subset rewritten as the row of the whole batch."""
    import re

    def swap(m: re.Match[str]) -> str:
        j = int(m.group(1))
        return f"row {row_ids[j]}" if 0 <= j < len(row_ids) else m.group(0)

    message = re.sub(r"row (\d+)", swap, exc.message, count=1)
    return RewardError(message, stage=exc.stage, lineno=exc.lineno, snippet=exc.snippet, details=exc.details)


def _numeric(values: list[Any], n: int) -> np.ndarray | None:
    """``values`` as a float64 (n,) array if they are all plain numbers, else None."""
    try:
        arr = np.array(values)
    except (ValueError, TypeError, OverflowError):
        return None
    if arr.dtype.kind not in "fiub":
        return None
    if arr.shape == (n, 1):
        arr = arr.reshape(n)
    if arr.shape != (n,):
        return None
    return arr.astype(np.float64, copy=False)


def _reward_array(rewards: list[Any], *, stage: str, offset: int) -> np.ndarray:
    n = len(rewards)
    arr = _numeric(rewards, n)
    if arr is not None:
        return arr
    return np.array([reward_number(r, stage=stage, row=offset + i) for i, r in enumerate(rewards)], dtype=np.float64)


def _component_arrays(
    comps: list[Any], n: int, names: Sequence[str], skip: frozenset[str] | set[str], *, stage: str, offset: int
) -> tuple[dict[str, np.ndarray], int, list[str]]:
    if not all(type(c) is dict for c in comps):
        fixed = []
        for i, c in enumerate(comps):
            if type(c) is dict:
                fixed.append(c)
                continue
            _, mapping = split_output((0.0, c), stage=stage, row=offset + i)
            fixed.append(dict(mapping))
        comps = fixed
    keys = set().union(*comps) if comps else set()
    by_name = {str(k): k for k in keys}
    order = [nm for nm in names if nm in by_name]
    for nm in [str(k) for k in (comps[0] if comps else ())] + sorted(by_name):
        if nm not in order:
            order.append(nm)
    out: dict[str, np.ndarray] = {}
    bad = 0
    for name in order:
        if name in skip:
            continue
        key = by_name[name]
        values = [c.get(key, 0.0) for c in comps]
        arr = _numeric(values, n)
        if arr is None:
            numbers = [as_number(v) for v in values]
            bad += sum(1 for v in numbers if v is None)
            arr = np.array([0.0 if v is None else v for v in numbers], dtype=np.float64)
        out[name] = arr
    for name in names:  # a known component absent from every row of this batch
        if name not in out and name not in skip:
            out[name] = np.zeros(n, dtype=np.float64)
    return out, bad, order
