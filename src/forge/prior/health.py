"""Whether a pretraining stays healthy, judged from the metrics it logs as it goes.

Two signs of a prior that will not serve, both seen on bodies the defaults were not tuned on:

* **A value beyond its bound.** HILP's reward is -1 per step, so no value can lie below
  -1/(1-γ) (-50 at γ = 0.98). A mean value past it means the features have stopped measuring time.
* **A loss that keeps growing.** φ's TD loss settles within a few times its early value on a body
  that trains well (3.9x on the cheetah, 9x on Walker2d from step 500 to step 10,000); a diverging
  one grew 800,000-fold. The check compares the latest loss with the one logged at step
  ``REFERENCE_STEP`` (the loss of freshly initialised features is no fair yardstick), or with the
  first one logged in a shorter training.

:class:`HealthMonitor` is fed each logged row, warns once per problem while the training runs, and
its :meth:`~HealthMonitor.summary` goes into the prior's manifest, where ``forge coverage`` shows it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

log = logging.getLogger(__name__)

LOSS_GROWTH_LIMIT = 20.0
"""φ loss may end at most this many times its reference value."""
REFERENCE_STEP = 500
"""The step whose logged φ loss is the reference (the first logged at or after it)."""


@dataclass
class HealthMonitor:
    """Tracks φ's loss and value mean over the logged rows of one training."""

    value_floor: float
    """-1/(1-γ): the least value a state-goal pair can have."""
    growth_limit: float = field(default_factory=lambda: LOSS_GROWTH_LIMIT)
    reference_step: int = REFERENCE_STEP
    first_loss: float | None = None
    first_step: int | None = None
    last_loss: float | None = None
    last_step: int | None = None
    lowest_v_mean: float | None = None
    lowest_v_min: float | None = None
    problems: dict[str, str] = field(default_factory=dict)
    """One sentence per kind of problem (``value_bound``, ``loss_growth``, ``non_finite``), first seen."""

    def observe(self, row: Mapping[str, Any]) -> list[str]:
        """Take one logged row (``step``, ``phi_loss``, ``v_mean``, optionally ``v_min``); return the
        problems it revealed for the first time (each also logged as a warning)."""
        step, loss, v_mean = int(row["step"]), float(row["phi_loss"]), float(row["v_mean"])
        new: list[str] = []
        if not (math.isfinite(loss) and math.isfinite(v_mean)):
            new += self._flag("non_finite", f"φ loss or value turned non-finite at step {step:,}")
        early = self.first_step is not None and self.first_step < self.reference_step
        if math.isfinite(loss) and (self.first_loss is None or (early and step >= self.reference_step)):
            self.first_loss, self.first_step = loss, step  # the reference: the first row at or after reference_step
        self.last_loss, self.last_step = loss, step
        self.lowest_v_mean = v_mean if self.lowest_v_mean is None else min(self.lowest_v_mean, v_mean)
        if "v_min" in row:
            v_min = float(row["v_min"])
            self.lowest_v_min = v_min if self.lowest_v_min is None else min(self.lowest_v_min, v_min)
        if v_mean < self.value_floor:
            new += self._flag("value_bound", f"the mean value {v_mean:.1f} at step {step:,} lies below its bound "
                                             f"{self.value_floor:.1f} = -1/(1-gamma)")
        growth = self.loss_growth
        if growth is not None and growth > self.growth_limit:
            new += self._flag("loss_growth", f"φ loss grew {growth:,.0f}x from step {self.first_step:,} to step "
                                             f"{step:,} (more than {self.growth_limit:g}x)")
        return new

    def _flag(self, kind: str, sentence: str) -> list[str]:
        if kind in self.problems:
            return []
        self.problems[kind] = sentence
        log.warning("pretraining looks unhealthy: %s", sentence)
        return [sentence]

    @property
    def loss_growth(self) -> float | None:
        if self.first_loss is None or self.last_loss is None or self.first_loss <= 0:
            return None
        return self.last_loss / self.first_loss

    @property
    def healthy(self) -> bool:
        return not self.problems

    def summary(self) -> dict[str, Any]:
        """What the manifest records under ``health``."""
        growth = self.loss_growth
        return {
            "healthy": self.healthy,
            "problems": list(self.problems.values()),
            "value_floor": self.value_floor,
            "lowest_v_mean": self.lowest_v_mean,
            "lowest_v_min": self.lowest_v_min,
            "phi_loss_first": self.first_loss,
            "phi_loss_first_step": self.first_step,
            "phi_loss_last": self.last_loss,
            "phi_loss_last_step": self.last_step,
            "phi_loss_growth": None if growth is None else round(growth, 3),
            "growth_limit": self.growth_limit,
        }
