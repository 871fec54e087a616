"""Turn a saved checkpoint back into a policy callable, on CPU or CUDA, without the run that made it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from forge.adapt.candidate import SAC_LEARNER
from forge.adapt.checkpoint import Checkpoint
from forge.adapt.sf_checkpoint import SF_KIND, ActionScale, build_sf_networks
from forge.errors import ForgeError
from forge.tasks import Policy, TaskSpec


def load_policy(checkpoint: Checkpoint, task: TaskSpec, device: str = "cpu") -> Policy:
    """A deterministic policy ``obs -> env action`` for a FORGE or SB3-SAC checkpoint."""
    saved_task = checkpoint.meta.get("task")
    if saved_task and saved_task != task.name:
        embodiment = checkpoint.meta.get("embodiment")
        if embodiment and embodiment != task.embodiment:
            raise ForgeError(f"checkpoint was trained on {saved_task!r} ({embodiment}); it cannot act in {task.name!r} ({task.embodiment})")
    if checkpoint.kind == SAC_LEARNER:
        from forge.adapt.sac import sac_policy_from_checkpoint

        return sac_policy_from_checkpoint(task, checkpoint, device)
    if checkpoint.kind != SF_KIND:
        raise ForgeError(f"unknown checkpoint kind {checkpoint.kind!r}")
    actor, _ = build_sf_networks(checkpoint, device)
    return skill_policy(actor, checkpoint.tensors["z_hat"].to(device), task, device)


def skill_policy(actor: torch.nn.Module, z_hat: torch.Tensor, task: TaskSpec, device: str = "cpu") -> Policy:
    """mu(s, z_hat) without noise, rescaled to the task's action box."""
    env = task.make_env()
    scale = ActionScale(env.action_space)
    env.close()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            o = torch.as_tensor(obs, dtype=torch.float32, device=device)[None]
            return scale.to_env(actor(o, z_hat[None])[0].cpu().numpy())

    return act


def resolve_checkpoint_dir(path: str) -> Path:
    """A checkpoint folder from a checkpoint, an individual's folder, or a run (its fittest individual)."""
    p = Path(path)
    if (p / "state.json").is_file():  # a run directory: its state names the fittest individual
        from forge.io import read_json

        best = read_json(p / "state.json").get("best")
        if not best:
            raise ForgeError(f"run {p} has no successful individual yet, so there is no policy to load")
        p = p / "individuals" / str(best["id"])
    if (p / "checkpoint").is_dir():
        p = p / "checkpoint"
    return p


def policy_from_any(path: str, task: TaskSpec, device: str = "cpu") -> tuple[Policy, dict[str, Any]]:
    """Load a policy from a checkpoint folder, an individual's folder or a run directory."""
    p = resolve_checkpoint_dir(path)
    ckpt = Checkpoint.load(p, device)
    return load_policy(ckpt, task, device), ckpt.meta
