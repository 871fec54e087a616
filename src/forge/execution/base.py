"""The executor interface the evolution loop drives, and the stream of jobs it hands over."""

from __future__ import annotations

import queue
from typing import Callable, Iterable, Iterator, Protocol, Sequence, Union

from forge.adapt.candidate import CandidateResult
from forge.execution.jobs import CandidateJob

ResultCallback = Callable[[CandidateJob, CandidateResult], None]
"""Called in the driver once per finished candidate, in completion order; the driver writes the run."""
EventCallback = Callable[[str, str, int], None]
"""``(kind, candidate id, env steps so far)`` with kind ``"start"`` or ``"progress"``; for live views."""


class JobStream:
    """Jobs that become ready over time: the loop puts a candidate's job in as soon as its reward is
    accepted, so training starts while the designer is still writing the other rewards (an LLM's
    reply takes seconds to minutes). :meth:`finish` says no more will come.

    An executor either iterates it (blocking until the next job, what a one-at-a-time executor
    wants) or polls :meth:`ready` between checks on what it already runs. Safe to fill from threads.
    """

    _END = object()

    def __init__(self) -> None:
        self._queue: "queue.Queue[object]" = queue.Queue()
        self._ended = False

    @classmethod
    def of(cls, jobs: Iterable[CandidateJob]) -> "JobStream":
        """A finished stream holding ``jobs`` (what a plain list of jobs means)."""
        stream = cls()
        for job in jobs:
            stream.put(job)
        stream.finish()
        return stream

    def put(self, job: CandidateJob) -> None:
        self._queue.put(job)

    def finish(self) -> None:
        """No more jobs will be put (idempotent); an iterator or a poller ends once it took the rest."""
        self._queue.put(self._END)

    @property
    def ended(self) -> bool:
        """True once :meth:`finish` was called and every job has been taken."""
        return self._ended

    def next(self, timeout: float | None = None) -> CandidateJob | None:
        """The next job, waiting up to ``timeout`` seconds (None: until one comes); None when the
        stream has ended or nothing came in time."""
        if self._ended:
            return None
        try:
            item = self._queue.get(timeout=timeout) if timeout != 0 else self._queue.get_nowait()
        except queue.Empty:
            return None
        if item is self._END:
            self._ended = True
            return None
        return item  # type: ignore[return-value]

    def ready(self) -> list[CandidateJob]:
        """Every job that can be taken now, without waiting."""
        out = []
        while (job := self.next(timeout=0)) is not None:
            out.append(job)
        return out

    def __iter__(self) -> Iterator[CandidateJob]:
        while not self._ended:  # short waits, so Ctrl-C is never stuck in a blocking get
            job = self.next(timeout=0.5)
            if job is not None:
                yield job


Jobs = Union[Sequence[CandidateJob], JobStream]
"""What an executor runs: a list of jobs, or a stream that is filled while it runs."""


def as_stream(jobs: Jobs) -> JobStream:
    return jobs if isinstance(jobs, JobStream) else JobStream.of(jobs)


class Executor(Protocol):
    name: str

    def run(self, jobs: Jobs, on_result: ResultCallback, on_event: EventCallback | None = None) -> None:
        """Run every job, starting each as soon as it is ready and a worker is free; a crash, hang or
        exception in one candidate becomes that candidate's failure."""

    def close(self) -> None:
        """Release workers (idempotent)."""
