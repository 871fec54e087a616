"""The executor interface the evolution loop drives."""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

from forge.adapt.candidate import CandidateResult
from forge.execution.jobs import CandidateJob

ResultCallback = Callable[[CandidateJob, CandidateResult], None]
"""Called in the driver once per finished candidate, in completion order; the driver writes the run."""
EventCallback = Callable[[str, str, int], None]
"""``(kind, candidate id, env steps so far)`` with kind ``"start"`` or ``"progress"``; for live views."""


class Executor(Protocol):
    name: str

    def run(self, jobs: Sequence[CandidateJob], on_result: ResultCallback, on_event: EventCallback | None = None) -> None:
        """Run every job; a crash, hang or exception in one candidate becomes that candidate's failure."""

    def close(self) -> None:
        """Release workers (idempotent)."""
