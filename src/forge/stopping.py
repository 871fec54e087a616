"""SIGTERM stops a FORGE job the way Ctrl-C does.

Schedulers stop jobs with SIGTERM: Slurm on preemption or at the time limit (to every process of the
job step), ``timeout``, ``docker stop``, ``systemctl stop``, a plain ``kill``. Python's default for
SIGTERM is to die on the spot, so a run stopped that way kept ``"status": "running"`` and, worse, a
candidate worker killed by the same signal was recorded as a crashed candidate. The CLI therefore
turns the first SIGTERM into :class:`Terminated`, a ``KeyboardInterrupt``: every path that saves
progress on Ctrl-C saves it on SIGTERM too, and the run resumes with ``forge resume``. A second
SIGTERM kills at once, as one expects of a job that does not stop.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator


class Terminated(KeyboardInterrupt):
    """The process got SIGTERM; raised in the main thread wherever it happened to be."""


_received = threading.Event()
"""Set by the handler: a library that catches the interrupt and raises its own ``KeyboardInterrupt``
(``ray.wait`` does) loses the exception's type, not this."""


def stopped_by(stop: KeyboardInterrupt) -> str:
    """What stopped the job, for the message that says how to continue it."""
    return "SIGTERM" if isinstance(stop, Terminated) or _received.is_set() else "Ctrl-C"


def _on_sigterm(signum: int, frame: Any) -> None:
    _received.set()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM is not asked twice
    raise Terminated()


def stop_on_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread (the CLI calls this once at start)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


def stops_on_sigterm() -> bool:
    """Whether SIGTERM currently raises :class:`Terminated`."""
    return signal.getsignal(signal.SIGTERM) is _on_sigterm


@contextmanager
def sigterm_kept() -> Iterator[None]:
    """Keep FORGE's SIGTERM handling across a call that installs its own (``ray.init`` sets one that
    calls ``sys.exit``, which would end the job without saving its state). A handler that is not
    FORGE's is left to whoever installed it."""
    ours = threading.current_thread() is threading.main_thread() and stops_on_sigterm()
    try:
        yield
    finally:
        if ours:
            signal.signal(signal.SIGTERM, _on_sigterm)


@dataclass
class StopRequest:
    """A Ctrl-C or SIGTERM noted by :func:`stops_between_steps`, acted on by the loop at its next step
    boundary."""

    signum: int | None = None

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def interrupt(self) -> KeyboardInterrupt:
        """The exception the signal would have raised at once (:func:`stopped_by` names it)."""
        return Terminated() if self.signum == signal.SIGTERM else KeyboardInterrupt()


@contextmanager
def stops_between_steps() -> Iterator[StopRequest]:
    """Inside the block, the first Ctrl-C (or SIGTERM, where FORGE handles it) is only noted, so that a
    training loop can save its state at a step boundary: an interrupt in the middle of a step (one
    network updated, the other not) would leave a checkpoint that no uninterrupted run ever had. The
    loop checks ``request.requested`` after each step; a second signal stops at once, as without the
    block. Outside the main thread (where signals cannot be handled) the request is never set."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    caught = [s for s, ours in ((signal.SIGINT, signal.getsignal(signal.SIGINT) is signal.default_int_handler),
                                (signal.SIGTERM, stops_on_sigterm())) if ours]
    previous = {s: signal.getsignal(s) for s in caught}

    def note(signum: int, frame: Any) -> None:
        if request.requested:
            raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        request.signum = signum
        if signum == signal.SIGTERM:
            _received.set()

    for s in caught:
        signal.signal(s, note)
    try:
        yield request
    finally:
        for s, handler in previous.items():
            # after a SIGTERM a second one kills, as after FORGE's own handler
            signal.signal(s, signal.SIG_DFL if s == signal.SIGTERM and request.signum == s else handler)


def ignore_stop_signals() -> None:
    """For worker processes: Ctrl-C and SIGTERM sent to the whole process group (a terminal, Slurm)
    belong to the driver, which stops its workers itself; a worker that died of them first would be
    recorded as a crashed candidate."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def die_with_parent() -> None:
    """Linux: have the kernel kill this worker when the driver dies (e.g. SIGKILL), so no orphan trains on."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort off Linux
        pass
