"""Resource limits for the child processes that run untrusted reward code, and the process context.

Children come from a ``forkserver`` with NumPy preloaded: a fresh process costs about 10 ms instead
of the ~300 ms of ``spawn`` + ``import numpy``, and unlike plain ``fork`` the child inherits no
threads or state from a parent that may be running torch. Where ``forkserver`` does not exist the
children are spawned.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import types
from contextlib import contextmanager
from multiprocessing.context import BaseContext
from typing import Iterator

_PRELOAD = ["numpy", "forge.rewards.sandbox", "forge.rewards.rows", "forge.rewards.trial"]
_context: BaseContext | None = None
_start_lock = threading.RLock()
"""Serialises child starts: :func:`hidden_main` swaps a process-wide module, and designers trial
LLM replies from several threads at once."""


def process_context() -> BaseContext:
    """The multiprocessing context used for trials and relabel workers (created once)."""
    with _start_lock:
        return _context or _make_context()


def _make_context() -> BaseContext:
    global _context
    if _context is None:
        try:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(_PRELOAD)
            _start_forkserver()
        except ValueError:
            ctx = mp.get_context("spawn")
        _context = ctx
    return _context


_SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _start_forkserver() -> None:
    """Start the fork server with single-threaded BLAS: children do small per-row maths, and a
    BLAS thread pool re-created inside a child under an address-space cap can fail to start."""
    from multiprocessing import forkserver

    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
    os.environ.update(_SINGLE_THREAD)
    try:
        with hidden_main():
            forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def hidden_main() -> Iterator[None]:
    """Start child processes inside this block so they do not re-import the parent's ``__main__``.

    ``spawn`` and ``forkserver`` children normally re-run the parent's main script (as
    ``__mp_main__``) so that functions defined there can be unpickled. Our children only run
    functions from this package, and re-importing a main script such as the ``forge`` or
    ``pytest`` entry point would cost each child a few hundred milliseconds (and run whatever that
    script does at import). While the block runs, ``__main__`` is a bare module with no file.
    Starts from several threads are serialised.
    """
    with _start_lock:
        yield from _without_main()


def _without_main() -> Iterator[None]:
    saved = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    # A daemonic process (say, a multiprocessing.Pool worker running one candidate) may not start
    # children. The rule protects against orphans; ours do not linger (a trial child stops at its
    # CPU-time limit, a relabel worker exits when its parent's task queue closes), so the flag is
    # lifted while they start.
    config = getattr(mp.current_process(), "_config", {})
    daemon = config.get("daemon")
    if daemon:
        config["daemon"] = False
    try:
        yield
    finally:
        if saved is not None:
            sys.modules["__main__"] = saved
        if daemon:
            config["daemon"] = daemon


def _address_space_bytes() -> int | None:
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[0])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def apply_limits(memory_mb: int, cpu_s: float | None = None, extra_bytes: int = 0) -> None:
    """Cap this process: address space at its current size + ``memory_mb`` (+ ``extra_bytes`` for
    memory-mapped inputs), CPU seconds, no core dumps, no file writes.

    The cap is relative because the interpreter and NumPy already occupy a few hundred MB of
    address space before any reward code runs; ``memory_mb`` is what the program itself may take.
    """
    try:
        import resource
        import signal
    except ImportError:  # not a POSIX system: nothing to set
        return
    current = _address_space_bytes()
    if current is not None and memory_mb > 0:
        limit = current + memory_mb * 1024 * 1024 + extra_bytes
        _set(resource, resource.RLIMIT_AS, limit)
    if cpu_s is not None:
        _set(resource, resource.RLIMIT_CPU, int(cpu_s) + 1)
    _set(resource, resource.RLIMIT_CORE, 0)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails instead of killing
    _set(resource, resource.RLIMIT_FSIZE, 0)


def _set(resource, which: int, value: int) -> None:
    soft, hard = resource.getrlimit(which)
    if hard != resource.RLIM_INFINITY:
        value = min(value, hard)
    try:
        resource.setrlimit(which, (value, hard))
    except (ValueError, OSError):
        pass
