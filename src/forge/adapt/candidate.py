"""The contract between the evolution loop and the learners: what goes into and comes out of one
candidate's training. The loop never needs to know which learner ran."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from forge.adapt.checkpoint import Checkpoint

SF_LEARNER = "forge-sf"
"""The FORGE learner: inherited successor-feature fine-tuning (its checkpoints carry this kind)."""
SAC_LEARNER = "sb3-sac"
"""Stable-Baselines3 SAC from scratch or from a SAC parent (REvolve-auto, inherit-only)."""
LEARNERS = (SF_LEARNER, SAC_LEARNER)


@dataclass
class CandidateResult:
    """Outcome of training one candidate reward.

    A failed candidate (rejected reward, exception, non-finite values, time limit) has ``error`` set,
    ``fitness`` 0.0 and usually no checkpoint; the run records it and goes on.
    """

    fitness: float
    checkpoint: Checkpoint | None
    evaluation: dict[str, Any] = field(default_factory=dict)  # EvalResult.to_dict()
    metrics: dict[str, Any] = field(default_factory=dict)  # training curves, z* fit, losses
    component_stats: dict[str, Any] = field(default_factory=dict)  # forge.rewards component summary
    env_steps: int = 0
    wall_time_s: float = 0.0
    error: str | None = None
    attempts: int = 1  # > 1 when the executor trained it again after losing a worker or node

    @property
    def ok(self) -> bool:
        return self.error is None

    @classmethod
    def failure(cls, error: str, wall_time_s: float = 0.0, env_steps: int = 0) -> "CandidateResult":
        return cls(fitness=0.0, checkpoint=None, error=error, wall_time_s=wall_time_s, env_steps=env_steps)
