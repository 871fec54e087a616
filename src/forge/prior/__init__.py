"""Upstream skill prior: RND exploration buffer, HILP features φ, skill-conditioned actor and
successor features, optional expert data, and the on-disk artifact downstream adaptation loads."""

from forge.prior.artifact import PriorNotFoundError, SkillPrior
from forge.prior.buffer import EpisodeBufferError, EpisodeBuffer, TorchTransitions
from forge.prior.config import BUFFER_VARIANTS, PriorConfig
from forge.prior.coverage import coverage, prior_coverage
from forge.prior.expert import ExpertDataError, load_expert
from forge.prior.hilp import HILP
from forge.prior.networks import Actor, FeatureNet, SuccessorFeatures
from forge.prior.pretrain import PriorTrainer, pretrain
from forge.prior.recording import collect_episodes
from forge.prior.exploration import explore
from forge.prior.rnd import RND
from forge.prior.sf import SFAgent

__all__ = [
    "Actor", "BUFFER_VARIANTS", "EpisodeBufferError", "EpisodeBuffer", "ExpertDataError", "FeatureNet", "HILP",
    "PriorConfig", "PriorNotFoundError", "PriorTrainer", "RND", "SFAgent", "SkillPrior", "SuccessorFeatures",
    "TorchTransitions", "collect_episodes", "coverage", "explore", "load_expert", "pretrain", "prior_coverage",
]
