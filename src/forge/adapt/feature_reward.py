"""A reward that is exactly linear in a prior's features, r = φ̃(s')ᵀw.

For such a reward the successor-feature value ψ(s, a, ẑ)ᵀw is exact (nothing is left for the
residual critic), so it isolates the learner from the question of how well the features express a
hand-written reward. Two uses: checking that fine-tuning from the pretrained π0/ψ0 improves on the
zero-shot policy (a test of the fine-tuner itself, docs/adapt.md), and probing what a prior's skills do — w = the least-squares
fit of some quantity on φ̃ is the "linear shadow" of that quantity, and comparing a policy's return
under the shadow with the quantity itself shows where the features can be gamed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import gymnasium as gym
import numpy as np
import torch

from forge.adapt.skill import fit_skill
from forge.errors import ForgeError

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior


class LinearFeatureReward:
    """Per-step reward φ̃(s')ᵀw, with the interface the fine-tuner expects of a candidate reward.

    It reads the post-step observation from the task's ``observation`` reward input, which the
    built-in tasks (and ``gym_task``) provide, so offline relabeling and online steps agree.
    """

    input_keys: tuple[str, ...] = ("observation",)

    def __init__(self, prior: "SkillPrior", weights: torch.Tensor):
        self.prior = prior
        self.weights = torch.as_tensor(weights, dtype=torch.float32, device=prior.device).reshape(-1)
        if self.weights.shape[0] != prior.feature_dim:
            raise ForgeError(f"weights have {self.weights.shape[0]} entries but the prior has {prior.feature_dim} features")

    @classmethod
    def shadow_of(cls, prior: "SkillPrior", values: np.ndarray, ridge: float = 1e-6) -> tuple["LinearFeatureReward", float]:
        """The least-squares linear stand-in for ``values`` (one per buffer row, on the post-step
        state) and the fit's R²: how much of the quantity the features can express."""
        values = np.asarray(values, dtype=np.float32).reshape(-1)
        if values.shape[0] != len(prior.buffer):
            raise ForgeError(f"{values.shape[0]} values for a buffer of {len(prior.buffer)} rows")
        features = prior.features_of(np.asarray(prior.buffer.next_observations))
        fit = fit_skill(features, torch.from_numpy(values.copy()).to(features.device), ridge)
        return cls(prior, fit.z), fit.r2

    def rewards(self, observations: np.ndarray) -> np.ndarray:
        return (self.prior.features_of(observations) @ self.weights).cpu().numpy()

    def episode_mean(self, episode: Any) -> float:
        """Mean per-step reward of a recorded :class:`~forge.tasks.rollout.Episode` (post-step states)."""
        return float(self.rewards(episode.observations[1:]).mean())

    def step_reward(self, env: gym.Env, obs: np.ndarray, action: np.ndarray, info: Mapping[str, Any]) -> tuple[float, dict]:
        return float(self.rewards(np.asarray(obs)[None])[0]), {}

    def batch_reward(self, inputs: Mapping[str, np.ndarray]) -> tuple[np.ndarray, dict]:
        if "observation" not in inputs:
            raise ForgeError("a linear feature reward needs the task's 'observation' reward input")
        return self.rewards(inputs["observation"]).astype(np.float32), {}

    def end_episode(self) -> None:
        pass

