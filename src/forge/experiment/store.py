"""The experiment directory: its spec, its cells' run directories, and the record of failed cells.

``EXP/experiment.json`` (and ``.yaml``) hold the spec; ``EXP/configs.json`` each cell's configuration as
resolved when the grid first ran it; ``EXP/<label>/<variant>/seed-N`` are the cells' run directories;
``EXP/cells.json`` lists the cells whose last attempt failed, with the error.
A cell's status is read from its own ``state.json``, so there is nothing else to keep in step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from forge.errors import ConfigError
from forge.experiment.spec import Cell, ExperimentSpec
from forge.io import atomic_write_json, atomic_write_text, read_json

SPEC_FILE = "experiment.json"
CELLS_FILE = "cells.json"
CONFIGS_FILE = "configs.json"


@dataclass(frozen=True)
class CellState:
    cell: Cell
    status: str  # pending | running | interrupted | finished | failed
    generation: int = 0
    generations: int = 0
    best: float | None = None
    error: str | None = None


class ExperimentStore:
    """The experiment directory: its spec, its cells' run directories and the cell status file."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def exists(self) -> bool:
        return (self.root / SPEC_FILE).is_file()

    def write_spec(self, spec: ExperimentSpec) -> None:
        import yaml

        atomic_write_json(self.root / SPEC_FILE, spec.to_dict())
        atomic_write_text(self.root / "experiment.yaml", yaml.safe_dump(spec.to_dict(), sort_keys=False))

    def read_spec(self) -> ExperimentSpec:
        path = self.root / SPEC_FILE
        if not path.is_file():
            raise ConfigError(f"{self.root} is not an experiment directory (no {SPEC_FILE}); start one with forge experiment")
        try:
            return ExperimentSpec.from_dict(read_json(path))
        except ValueError as exc:
            raise ConfigError(f"{path} is not valid JSON ({exc}); it was not written by forge experiment") from None

    def cell_dir(self, cell: Cell) -> Path:
        return self.root / cell.path

    def configs(self) -> dict[str, dict]:
        """Each cell's stored configuration (``config.json`` form) by cell path; {} before the first run."""
        path = self.root / CONFIGS_FILE
        if not path.is_file():
            return {}
        try:
            return dict(read_json(path))
        except ValueError as exc:
            raise ConfigError(f"{path} is not valid JSON ({exc}); it was not written by forge experiment") from None

    def write_configs(self, configs: Mapping[str, dict]) -> None:
        atomic_write_json(self.root / CONFIGS_FILE, dict(configs))

    def errors(self) -> dict[str, str]:
        path = self.root / CELLS_FILE
        return dict(read_json(path).get("failed", {})) if path.is_file() else {}

    def write_errors(self, errors: Mapping[str, str]) -> None:
        atomic_write_json(self.root / CELLS_FILE, {"failed": dict(sorted(errors.items()))})

    def state(self, cell: Cell, generations: int = 0) -> CellState:
        """What the cell's run directory says, plus a recorded failure if its last attempt failed."""
        path = self.cell_dir(cell) / "state.json"
        error = self.errors().get(cell.path)
        if not path.is_file():
            return CellState(cell, "failed" if error else "pending", generations=generations, error=error)
        try:
            state = read_json(path)
        except ValueError:
            return CellState(cell, "failed", generations=generations, error=f"unreadable {path}")
        best = (state.get("best") or {}).get("fitness")
        status = state.get("status", "running")
        if error and status != "finished":
            status = "failed"
        return CellState(cell, status, int(state.get("generation", 0)), generations, best, error)


def cell_states(root: str | Path) -> list[CellState]:
    """The state of every cell of an experiment directory (for ``forge experiment status``)."""
    store = ExperimentStore(root)
    spec = store.read_spec()
    return [store.state(c, spec.run_config(c).evolution.generations) for c in spec.cells()]
