"""Per-row evaluation of a large batch across worker processes.

A scalar-only reward costs a few microseconds per row in Python, so 100k rows take seconds on one
core; with the rows split across workers the time drops with the number of cores. Workers get the
program *source* and recompile it (functions from a restricted namespace do not pickle, and a
worker should not trust a code object it did not compile), and read the batch from ``.npy`` files
they memory-map, so the batch is written once instead of being pickled to every worker.
Workers run under the same address-space cap as the trial.
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Sequence

import numpy as np

from forge.rewards.errors import RewardError
from forge.rewards.limits import apply_limits, hidden_main, process_context
from forge.rewards.rows import RowsResult, evaluate_rows, row_lists
from forge.rewards.sandbox import compile_program
from forge.rewards.vector import readonly

_state: dict[str, Any] = {}
"""Per-worker-process state (the compiled program and the mapped arrays); empty in the parent."""


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _scratch_dir() -> str | None:
    """RAM-backed scratch space when there is one, so writing the batch costs no disk I/O."""
    shm = "/dev/shm"
    return shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None


def _init_worker(source: str, paths: list[str], memory_mb: int, mapped_bytes: int, names: list[str], skip: list[str]) -> None:
    apply_limits(memory_mb, extra_bytes=mapped_bytes)
    compiled = compile_program(source)
    _state.update(
        fn=compiled.fn,
        filename=compiled.filename,
        # np.asarray drops the memmap subclass, whose Python-level __getitem__ would make every
        # element access in the program several times slower
        arrays=[readonly(np.asarray(np.load(p, mmap_mode="r"))) for p in paths],
        names=names,
        skip=frozenset(skip),
    )


def _run_chunk(start: int, stop: int) -> RowsResult:
    with np.errstate(all="ignore"):
        return evaluate_rows(
            _state["fn"],
            row_lists(_state["arrays"], start, stop),
            filename=_state["filename"],
            names=_state["names"],
            skip=_state["skip"],
            offset=start,
        )


def evaluate_rows_parallel(
    source: str,
    arrays: Sequence[np.ndarray],
    *,
    workers: int,
    memory_mb: int,
    names: Sequence[str] = (),
    skip: frozenset[str] | set[str] = frozenset(),
) -> RowsResult:
    """Same result as :func:`forge.rewards.rows.evaluate_rows` over all rows, computed in ``workers``
    processes. A :class:`RewardError` from any chunk is raised for the earliest failing chunk."""
    n = len(arrays[0])
    bounds = np.linspace(0, n, workers + 1).round().astype(int)
    chunks = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    with tempfile.TemporaryDirectory(prefix="forge-relabel-", dir=_scratch_dir()) as tmp:
        paths = []
        for i, a in enumerate(arrays):
            path = os.path.join(tmp, f"input{i}.npy")
            np.save(path, np.ascontiguousarray(a), allow_pickle=False)
            paths.append(path)
        mapped = sum(int(np.asarray(a).nbytes) for a in arrays)
        try:
            with ProcessPoolExecutor(
                max_workers=len(chunks),
                mp_context=process_context(),
                initializer=_init_worker,
                initargs=(source, paths, memory_mb, mapped, list(names), sorted(skip)),
            ) as pool:
                with hidden_main():  # workers start on the first submit
                    futures = [pool.submit(_run_chunk, a, b) for a, b in chunks]
                try:
                    results = [f.result() for f in futures]
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
        except BrokenProcessPool:
            raise RewardError(
                "a relabel worker process died while running compute_reward (out of memory, or a crash)",
                stage="runtime",
            ) from None
    return merge(results, names)


def merge(results: Sequence[RowsResult], names: Sequence[str] = ()) -> RowsResult:
    """Concatenate chunk results; a component missing from a chunk is 0 on that chunk's rows."""
    order = list(names)
    for r in results:
        order.extend(k for k in r.components if k not in order)
    rewards = np.concatenate([r.rewards for r in results]) if results else np.zeros(0)
    comps = {
        k: np.concatenate(
            [r.components[k] if k in r.components else np.zeros(len(r.rewards)) for r in results]
        )
        for k in order
        if any(k in r.components for r in results)
    }
    return RowsResult(rewards, comps, sum(r.bad_component_values for r in results), order)
