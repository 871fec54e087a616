"""Rollouts of a prior's own skills: pi0(.|z) for random z, the data of a skill-conditioned round of
exploration.

RND exploration on a body that falls fills the buffer with falls: the agent that chases novelty
starts from standing every few dozen steps. A trained prior's actor, run for random skills, already
does other things (on Walker2d its episodes lasted 138 steps against 26 in the RND buffer), and a
prior pretrained again on the RND episodes plus these covers more of what the body can do
(docs/prior.md, "Exploration on bodies that fall"). ``forge collect PRIOR --task T --episodes N``
records them; ``forge pretrain --buffer rnd+expert --expert FILE --explore-from PRIOR`` trains on
them, and their env steps count in the new prior's cost.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:
    from forge.prior.artifact import SkillPrior


def random_skills(count: int, dim: int, seed: int) -> np.ndarray:
    """``count`` skills drawn uniformly on the sqrt(d)-sphere, where pretraining drew half of its own."""
    z = np.random.default_rng(seed).normal(size=(count, dim))
    return math.sqrt(dim) * z / np.linalg.norm(z, axis=1, keepdims=True)


def skill_policies(prior: "SkillPrior", count: int, noise: float = 0.2,
                   seed: int = 0) -> list[Callable[[np.ndarray], np.ndarray]]:
    """``count`` policies (observation -> env-space action), each pi0 for one random skill with Gaussian
    noise of ``noise`` on its [-1, 1] actions, so that episodes of one skill differ too."""
    centre, half = prior.action_scale()
    rng = np.random.default_rng(seed + 1)

    def policy_for(z: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        def act(obs: np.ndarray) -> np.ndarray:
            unit = (prior.act(obs, z) - centre) / half
            unit = np.clip(unit + rng.normal(0.0, noise, unit.shape), -1.0, 1.0)
            return (centre + half * unit).astype(np.float32)

        return act

    return [policy_for(z.astype(np.float32)) for z in random_skills(count, prior.feature_dim, seed)]
