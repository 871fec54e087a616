"""Progress of a long phase (exploration, pretraining), on a terminal and in a log file.

On a terminal it is a live rich bar. When stderr is not a terminal (``forge pretrain > log 2>&1``,
nohup, Slurm, CI) a live bar would write nothing until it stops, so a quarter of an hour would pass
with an empty log: there it prints one plain line at the first update, then at most every
``every_s`` seconds, and one at the end.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

PLAIN_EVERY_S = 30.0
"""Seconds between two plain progress lines in a log file."""


class ProgressBar:
    """Steps done of ``total``, their rate and phase-specific numbers; silent when disabled."""

    def __init__(self, total: int, label: str, enabled: bool, *, stream: TextIO | None = None,
                 every_s: float = PLAIN_EVERY_S, clock: Callable[[], float] = time.perf_counter):
        self.enabled = enabled and total > 0
        self.total, self.label, self.every_s, self.clock = total, label, every_s, clock
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = clock()
        self._last_line: float | None = None
        self._last: tuple[int, str] | None = None
        self.live = self.enabled and _is_terminal(self.stream)
        if not self.live:
            return
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"), TimeRemainingColumn(), console=Console(file=self.stream),
            transient=False,
        )
        self.progress.start()
        self.task = self.progress.add_task(label, total=total, info="")

    def update(self, done: int, episodes: int | None = None, value: float | None = None, info: str | None = None) -> None:
        if not self.enabled:
            return
        now = self.clock()
        if info is None:
            rate = done / max(now - self.t0, 1e-9)
            info = f"{rate:,.0f} steps/s  ep {episodes}  intrinsic {value:.3f}"
        if self.live:
            self.progress.update(self.task, completed=done, info=info)
            return
        self._last = (done, info)
        if self._last_line is None or now - self._last_line >= self.every_s:
            self._line(done, info, now)

    def _line(self, done: int, info: str, now: float) -> None:
        self._last_line = now
        pct = 100.0 * done / self.total
        print(f"{self.label}: {done:,}/{self.total:,} ({pct:.0f} %)  {info}  [{now - self.t0:,.0f} s]",
              file=self.stream, flush=True)

    def close(self) -> None:
        if not self.enabled:
            return
        if self.live:
            self.progress.stop()
        elif self._last is not None:
            self._line(*self._last, self.clock())


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or file-like stream without a terminal
        return False
