"""The live view of ``forge experiment``: cells done and to do, and the running cell's own run view."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rich.console import Console

from forge.experiment.runner import ExperimentObserver
from forge.experiment.spec import Cell, ExperimentSpec
from forge.experiment.store import CellState


class RichExperimentObserver(ExperimentObserver):
    """Cells done / to do, and inside the running cell the run's own live line and generation tables."""

    def __init__(self, console: Console | None = None, quiet_cells: bool = False) -> None:
        self.console = console or Console(stderr=True)
        self.quiet_cells = quiet_cells
        self.t0 = time.monotonic()
        self.done = 0
        self.total = 0

    def experiment_start(self, spec: ExperimentSpec, root: Path, todo: list[Cell]) -> None:
        self.total = len(spec.cells())
        self.done = self.total - len(todo)
        self.console.print(
            f"[bold]experiment[/] {root}: {len(spec.methods)} methods × {len(spec.variants)} variants × "
            f"{len(spec.seeds)} seeds = {self.total} cells, {len(todo)} to run")

    def cell_start(self, cell: Cell, index: int, total: int) -> Any:
        self.console.rule(f"cell {self.done + 1}/{self.total}: {cell.path}")
        if self.quiet_cells:
            return None
        from forge.evolution.view import RichObserver

        return RichObserver(self.console)

    def cell_end(self, state: CellState) -> None:
        self.done += state.status == "finished"
        best = "-" if state.best is None else f"{state.best:.4g}"
        colour = "green" if state.status == "finished" else "red"
        self.console.print(f"[{colour}]{state.status}[/] {state.cell.path}: best {best}"
                           + (f" ({state.error.splitlines()[0]})" if state.error else "")
                           + f"   [{self.done}/{self.total} cells, {time.monotonic() - self.t0:.0f} s]")

    def poll(self, states: list[CellState]) -> None:
        now = time.monotonic()
        if now - getattr(self, "_last_poll", 0.0) < 30:
            return
        self._last_poll = now
        running = ", ".join(f"{s.cell.path} gen {s.generation}/{s.generations}" for s in states)
        self.console.print(f"[dim]{self.done}/{self.total} cells done; running: {running}[/]")
