"""Serial executor: one candidate at a time, each inside a child process with a wall-clock limit.

The child is a long-lived ``spawn`` worker that loads the prior once and trains candidates one
after another (importing torch and loading the prior per candidate would cost seconds each). If a
candidate crashes the worker (segfault, ``os._exit``, out of memory) or outlives its limit, the
worker is killed, that one candidate is recorded as failed, and a fresh worker takes the next one.
"""

from __future__ import annotations

import atexit
import logging
import multiprocessing as mp
import os
import time
from typing import TYPE_CHECKING, Any, Callable

from forge.adapt.candidate import CandidateResult
from forge.device import default_device
from forge.execution.base import EventCallback, Jobs, ResultCallback, as_stream
from forge.execution.jobs import (
    DEFAULT_TRAINER,
    CandidateJob,
    Trainer,
    load_prior,
    payload_to_result,
    run_job,
    set_threads,
)
from forge.stopping import die_with_parent, ignore_stop_signals

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

log = logging.getLogger(__name__)
PriorLoader = Callable[[str, str], Any]


def _worker_main(conn: Any, trainer: str | Trainer, prior_dir: str | None, device: str | None,
                 threads: int | None, prior_loader: PriorLoader | None, log_path: str | None = None) -> None:
    die_with_parent()
    if log_path is not None:  # C-level chatter (MuJoCo notices) would tear the live view apart
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
    ignore_stop_signals()  # Ctrl-C and SIGTERM belong to the driver, which stops us cleanly
    set_threads(threads)
    dev = device or default_device()
    prior: "SkillPrior | None" = None
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            conn.send(("start", job.id, 0))  # the driver's time limit counts from here, not from our spawn
        except (BrokenPipeError, OSError):
            return
        last = [0.0]

        def progress(steps: int, _id: str = job.id) -> None:
            now = time.monotonic()
            if now - last[0] >= 0.25:
                last[0] = now
                try:
                    conn.send(("progress", _id, int(steps)))
                except (BrokenPipeError, OSError):
                    os._exit(0)

        if job.uses_prior and prior is None and prior_dir is not None:
            try:
                prior = (prior_loader or load_prior)(prior_dir, dev)
            except Exception as exc:  # noqa: BLE001
                conn.send(("done", job.id, {"fitness": 0.0, "error": f"could not load the prior {prior_dir}: {exc}"}))
                continue
        payload = run_job(job, trainer, prior, progress)
        try:
            conn.send(("done", job.id, payload))
        except (BrokenPipeError, OSError):
            return


WORKER_START_S = 300.0
"""Seconds a worker may take from receiving a job to starting it (spawning and imports)."""

_LIVE: "set[SerialExecutor]" = set()  # executors not closed yet (close() removes its own)


@atexit.register
def _kill_live_workers() -> None:
    """At interpreter exit, no candidate worker outlives the driver (one hook for every executor)."""
    for executor in list(_LIVE):
        executor._kill()


class SerialExecutor:
    """Runs candidates one after another in a child process (see the module docstring).

    ``trainer`` is a callable or a ``"module:function"`` name with ``train_candidate``'s signature; it
    must be importable in a fresh process (the ``spawn`` start method re-imports it by name).
    """

    name = "serial"

    def __init__(
        self,
        trainer: str | Trainer = DEFAULT_TRAINER,
        prior_dir: str | None = None,
        *,
        timeout_s: float | None = None,
        torch_threads: int | None = None,
        device: str | None = None,
        fresh_process: bool = False,
        prior_loader: PriorLoader | None = None,
        capture_output: bool = True,
    ) -> None:
        self.trainer = trainer
        self.prior_dir = prior_dir
        self.timeout_s = timeout_s
        # One thread unless told otherwise: on a shared or busy machine torch's OpenMP pool with more
        # threads than free cores can run small ops a thousand times slower (measured here: 6 ms vs 13 s).
        self.torch_threads = torch_threads if torch_threads is not None else 1
        self.device = device
        self.fresh_process = fresh_process
        self.prior_loader = prior_loader
        # The worker's stdout/stderr go to a log outside the run directory (only the driver writes
        # there); a crash report quotes its last lines. ``capture_output=False`` keeps the terminal.
        self.log_path: str | None = None
        self._keep_log = False
        if capture_output:
            import tempfile

            fd, self.log_path = tempfile.mkstemp(prefix="forge-worker-", suffix=".log")
            os.close(fd)
        self._ctx = mp.get_context("spawn")
        self._proc: Any = None
        self._conn: Any = None
        _LIVE.add(self)  # the worker is not a daemon: one exit hook kills every live executor's worker

    # --- worker lifecycle --------------------------------------------------------------------
    def _log_tail(self, lines: int = 15) -> str:
        if self.log_path is None or not os.path.exists(self.log_path):
            return ""
        with open(self.log_path, "rb") as fh:
            fh.seek(max(0, os.path.getsize(self.log_path) - 8192))
            tail = fh.read().decode("utf-8", "replace").splitlines()[-lines:]
        return ("\nlast lines of the worker's output (" + self.log_path + "):\n" + "\n".join(tail)) if tail else ""

    def _start(self) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        self._proc = self._ctx.Process(
            target=_worker_main,
            args=(child, self.trainer, self.prior_dir, self.device, self.torch_threads, self.prior_loader,
                  self.log_path),
            # Not a daemon: a candidate may start processes of its own (the reward trial and the
            # relabeling pool do). The driver kills it on close, and the kernel if the driver dies.
            daemon=False,
            name="forge-candidate",
        )
        self._proc.start()
        child.close()
        self._conn = parent

    def _kill(self) -> None:
        if self._proc is not None and self._proc.pid is not None:  # a process that never started has no pid
            if self._proc.is_alive():
                self._proc.kill()
            self._proc.join(timeout=10)
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None

    def close(self) -> None:
        if self._proc is not None and self._proc.is_alive() and self._conn is not None:
            try:
                self._conn.send(None)
                self._proc.join(timeout=5)
            except (BrokenPipeError, OSError):
                pass
        self._kill()
        _LIVE.discard(self)
        if self.log_path is not None and not self._keep_log and os.path.exists(self.log_path):
            os.unlink(self.log_path)

    def __enter__(self) -> "SerialExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # --- running -----------------------------------------------------------------------------
    def run_one(self, job: CandidateJob, on_event: EventCallback | None = None) -> CandidateResult:
        if self._proc is None or not self._proc.is_alive():
            self._kill()
            self._start()
        start = time.monotonic()
        # The limit counts from the worker's "start": a worker spawned just now (the first candidate,
        # or the one after a crash) first imports torch and the learner, which takes seconds on a
        # slow or busy machine and is no candidate's fault. A worker that never gets that far is
        # caught by WORKER_START_S.
        deadline: float | None = start + WORKER_START_S
        started = False
        try:
            self._conn.send(job)
        except (BrokenPipeError, OSError):
            self._kill()
            return CandidateResult.failure("the candidate worker process died before it received the job")
        while True:
            try:
                ready = self._conn.poll(0.2)
                if ready:
                    kind, jid, data = self._conn.recv()
                    if kind == "start":
                        started = True
                        start = time.monotonic()
                        deadline = None if self.timeout_s is None else start + float(self.timeout_s)
                        if on_event:
                            on_event("start", jid, 0)
                    elif kind == "progress" and on_event:
                        on_event("progress", jid, data)
                    elif kind == "done":
                        if self.fresh_process:
                            self.close()
                        return payload_to_result(data)
                    continue
            except (EOFError, OSError):
                pass  # the worker died; fall through to the liveness check
            if not self._proc.is_alive():
                code = self._proc.exitcode
                self._kill()
                self._keep_log = True  # the failure message points at it
                return CandidateResult.failure(
                    f"the candidate's worker process died (exit code {code}): the reward or learner crashed it"
                    + self._log_tail(),
                    wall_time_s=time.monotonic() - start,
                )
            if deadline is not None and time.monotonic() > deadline:
                self._kill()
                if not started:
                    return CandidateResult.failure(
                        f"the candidate's worker did not start within {WORKER_START_S:g} s (importing the learner)"
                        + self._log_tail(), wall_time_s=time.monotonic() - start,
                    )
                return CandidateResult.failure(
                    f"the candidate exceeded its wall-clock limit of {self.timeout_s:g} s and was stopped",
                    wall_time_s=time.monotonic() - start,
                )

    def run(self, jobs: Jobs, on_result: ResultCallback, on_event: EventCallback | None = None) -> None:
        """Run ``jobs`` in order, each as soon as it is ready; ``on_result(job, result)`` is called in
        the driver after each one."""
        try:
            for job in as_stream(jobs):
                on_result(job, self.run_one(job, on_event))
        except BaseException:
            self._kill()  # Ctrl-C or a driver error: the in-flight candidate is simply not recorded
            raise
