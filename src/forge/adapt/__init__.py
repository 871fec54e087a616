"""Downstream adaptation: skill inference, inherited fine-tuning, SAC baselines, one training entry point."""

from forge.adapt.candidate import LEARNERS, CandidateResult
from forge.adapt.checkpoint import Checkpoint
from forge.adapt.config import AdaptConfig
from forge.adapt.skill import SkillFit, fit_skill, normalize_skill, refit_skill
from forge.adapt.train import train_candidate

__all__ = [
    "LEARNERS",
    "AdaptConfig",
    "CandidateResult",
    "Checkpoint",
    "SkillFit",
    "fit_skill",
    "normalize_skill",
    "refit_skill",
    "train_candidate",
]
