"""A run's progress (``state.json``) as a typed object: where the search is and what it has spent.

The loop updates one :class:`RunState` as it goes and the store writes it after every finished
candidate, so a killed run resumes from the last one. Everything else a run records (configuration,
proposals, results, generation summaries) lives in files of its own (docs/evolution.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from forge.evolution import database as dbf
from forge.evolution.planning import ChildPlan

STATUSES = ("running", "finished", "interrupted", "stopped")
"""running (or killed while running), finished, interrupted (Ctrl-C, SIGTERM) or stopped (the designer
became unavailable): every status but finished continues with ``forge resume``."""


@dataclass
class RunState:
    """Where a run stands: the generation in progress, its plans once drawn, the programs database
    it started from, and the counters."""

    generation: int
    """The generation in progress (= generations finished)."""
    database: dbf.Database
    """The islands at the start of ``generation``."""
    plans: list[ChildPlan] | None = None
    """The generation's child plans, drawn once on first entry and read back on a resume; None until then."""
    status: str = "running"
    wall_time_s: float = 0.0
    """Wall time of every session of the run together."""
    costs: dict[str, Any] = field(default_factory=dict)
    """The cost counters (:meth:`forge.evolution.store.RunStore.costs`), recomputed at every save."""
    best: dict[str, Any] | None = None
    """``{"id", "fitness"}`` of the fittest individual so far."""
    rng: dict[str, Any] = field(default_factory=dict)
    """How the run's random draws are derived (informational: every draw comes from the seed)."""

    @classmethod
    def initial(cls, islands: int, seed: int) -> "RunState":
        return cls(generation=0, database=dbf.empty_database(islands),
                   rng={"seed": seed, "scheme": "SeedSequence(seed, spawn_key=(generation, child))"})

    @property
    def finished(self) -> bool:
        return self.status == "finished"

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "generation": self.generation,
            "database": self.database.to_dict(),
            "plans": None if self.plans is None else [p.to_dict() for p in self.plans],
            "wall_time_s": self.wall_time_s,
            "rng": dict(self.rng),
            "costs": dict(self.costs),
            "best": None if self.best is None else dict(self.best),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RunState":
        """A stored state; keys earlier versions wrote and nothing reads (``finished``) are ignored."""
        status = str(d.get("status", "running"))
        if status not in STATUSES:
            raise ValueError(f"unknown run status {status!r}")
        plans = d.get("plans")
        return cls(
            generation=int(d["generation"]),
            database=dbf.Database.from_dict(d["database"]),
            plans=None if plans is None else [ChildPlan.from_dict(p) for p in plans],
            status=status,
            wall_time_s=float(d.get("wall_time_s", 0.0)),
            costs=dict(d.get("costs") or {}),
            best=dict(d["best"]) if d.get("best") else None,
            rng=dict(d.get("rng") or {}),
        )
