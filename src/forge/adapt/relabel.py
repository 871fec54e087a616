"""The offline half of fine-tuning: a subset of the prior's buffer relabeled with one candidate reward.

Relabeling reads each transition's stored reward inputs, so an offline reward is what an online step with
the same inputs would have given; it runs once per candidate, before the skill fit (docs/adapt.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch

from forge.adapt.reward_env import CandidateReward
from forge.errors import ForgeError

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.adapt.sf_checkpoint import ActionScale
    from forge.prior.artifact import SkillPrior


@dataclass
class OfflineData:
    """The relabeled subset of the prior buffer, as device tensors."""

    obs: torch.Tensor
    action: torch.Tensor
    next_obs: torch.Tensor
    phi_next: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor
    in_task: torch.Tensor | None = None  # per row, whether it starts in the task's states (when the task names them)

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def relabel_prior(
    prior: "SkillPrior", reward: CandidateReward, size: int, seed: int, device: str, scale: "ActionScale",
    task_states: Callable[[np.ndarray], np.ndarray] | None = None, only_task_states: bool = False,
) -> OfflineData:
    """Relabel ``size`` random transitions of the prior buffer (all usable ones if there are fewer).

    Rows whose stored reward inputs are incomplete (expert data without simulator state) are left
    out, so every offline reward comes from the same inputs an online step would give. With
    ``task_states`` (``TaskSpec.task_states``) each row is marked by whether it starts where the task's
    episodes can be (``OfflineData.in_task``, for the in-task skill fit that is reported); with
    ``only_task_states`` too, the other rows are left out and a row that ends outside counts as
    terminal, as the task's own step would. Buffer actions are in env units; the actor and psi work
    in [-1, 1], so they are rescaled here once.
    """
    buffer = prior.buffer
    usable = np.flatnonzero(buffer.complete_mask(reward.input_keys))
    if usable.size == 0:
        raise ForgeError(
            "no transition in the prior's buffer has every input this reward reads; "
            "pretrain with a buffer that stores them (RND exploration does)"
        )
    if task_states is not None and only_task_states:
        usable = usable[_task_rows(task_states, buffer.observations)[usable]]
        if usable.size == 0:
            raise ForgeError("no transition in the prior's buffer starts in a state this task's episodes can be in "
                             "(TaskSpec.task_states); fine-tune with adapt.relabel_task_states=false, or pretrain "
                             "a prior that explores the task's states")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(usable, size=size, replace=False)) if size < usable.size else usable
    rewards, _ = reward.batch_reward(buffer.reward_inputs(idx))
    as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32, device=device)  # noqa: E731
    next_rows = buffer.next_observations[idx]  # one copy of the chosen rows, for the features and the task
    next_obs = as_t(next_rows)
    phi_next = prior.features_of(next_obs)
    terminated = np.asarray(buffer.terminated[idx], dtype=bool).reshape(-1)
    obs_rows = buffer.observations[idx]
    in_task = None
    if task_states is not None:  # under only_task_states every chosen row starts inside already
        inside = np.ones(len(idx), bool) if only_task_states else _task_rows(task_states, obs_rows)
        in_task = torch.as_tensor(inside, device=device)
        if only_task_states:
            terminated = terminated | ~_task_rows(task_states, next_rows)
    return OfflineData(
        obs=as_t(obs_rows),
        action=as_t(scale.from_env(buffer.actions[idx])).clamp_(-1.0, 1.0),
        next_obs=next_obs,
        phi_next=phi_next,
        reward=as_t(rewards).reshape(-1),
        not_done=1.0 - as_t(terminated),
        in_task=in_task,
    )


def _task_rows(task_states: Callable[[np.ndarray], np.ndarray], observations: np.ndarray) -> np.ndarray:
    """``task_states`` of ``observations`` as one boolean per row (a task's own code: checked here)."""
    inside = np.asarray(task_states(observations))
    if inside.shape != (len(observations),):
        raise ForgeError(f"TaskSpec.task_states must return one boolean per observation row, {len(observations)} "
                         f"here; it returned shape {inside.shape}")
    return inside.astype(bool)
