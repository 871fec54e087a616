"""The FORGE learner's checkpoint format: actor and successor features, their sizes, the skill z.

Everything that writes or reads a ``forge-sf`` checkpoint lives here, so the fine-tuner (which writes
them) and policy loading (which reads them) depend on this module and not on each other.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from forge.adapt.candidate import SF_LEARNER
from forge.adapt.checkpoint import Checkpoint
from forge.adapt.skill import SkillFit
from forge.errors import ForgeError
from forge.prior.recording import unit_action_scale

SF_KIND = SF_LEARNER  # a checkpoint names the learner that can resume it


class ActionScale:
    """Maps the actor's [-1, 1] output to the env's action box and back."""

    def __init__(self, space: gym.spaces.Box):
        self.center, self.half = unit_action_scale(space)  # the same mapping pretraining used

    def to_env(self, a: np.ndarray) -> np.ndarray:
        return self.center + self.half * a

    def from_env(self, a: np.ndarray) -> np.ndarray:
        return (np.asarray(a, dtype=np.float32) - self.center) / self.half


def network_shapes(actor: torch.nn.Module, sf: torch.nn.Module) -> dict[str, dict[str, int]]:
    """Constructor arguments of the actor and successor features, stored in checkpoint metadata."""
    return {
        "actor": {k: int(getattr(actor, k)) for k in ("obs_dim", "act_dim", "z_dim", "hidden")},
        "sf": {k: int(getattr(sf, k)) for k in ("obs_dim", "act_dim", "z_dim", "hidden", "n_critics")},
    }


def build_sf_networks(checkpoint: Checkpoint, device: str = "cpu") -> tuple[torch.nn.Module, torch.nn.Module]:
    from forge.prior import Actor, SuccessorFeatures

    shapes = checkpoint.meta.get("networks")
    if not shapes:
        raise ForgeError("this checkpoint does not record its network sizes; it was not written by FORGE's fine-tuner")
    actor = Actor(**shapes["actor"]).to(device)
    sf = SuccessorFeatures(**shapes["sf"]).to(device)
    load_sf_weights(actor, sf, Checkpoint(checkpoint.kind, {k: v.to(device) for k, v in checkpoint.tensors.items()}, checkpoint.meta))
    return actor.eval(), sf.eval()


def sf_checkpoint(actor: torch.nn.Module, sf: torch.nn.Module, fit: SkillFit, meta: dict[str, Any]) -> Checkpoint:
    tensors = {f"actor.{k}": v for k, v in actor.state_dict().items()}
    tensors.update({f"sf.{k}": v for k, v in sf.state_dict().items()})
    tensors["z"] = fit.z
    tensors["z_hat"] = fit.z_hat
    return Checkpoint.of(SF_KIND, tensors, meta)


def load_sf_weights(actor: torch.nn.Module, sf: torch.nn.Module, checkpoint: Checkpoint) -> None:
    if checkpoint.kind != SF_KIND:
        raise ForgeError(f"FORGE fine-tuning continues {SF_KIND!r} checkpoints, but the parent is {checkpoint.kind!r}")
    actor.load_state_dict({k.removeprefix("actor."): v for k, v in checkpoint.tensors.items() if k.startswith("actor.")})
    sf.load_state_dict({k.removeprefix("sf."): v for k, v in checkpoint.tensors.items() if k.startswith("sf.")})
