"""Turn a saved checkpoint back into a policy callable, on CPU or CUDA, without the run that made it."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from forge.adapt.checkpoint import Checkpoint
from forge.errors import ForgeError
from forge.tasks import Policy, TaskSpec


def network_shapes(actor: torch.nn.Module, sf: torch.nn.Module) -> dict[str, dict[str, int]]:
    """Constructor arguments of the actor and successor features, stored in checkpoint metadata."""
    return {
        "actor": {k: int(getattr(actor, k)) for k in ("obs_dim", "act_dim", "z_dim", "hidden")},
        "sf": {k: int(getattr(sf, k)) for k in ("obs_dim", "act_dim", "z_dim", "hidden", "n_critics")},
    }


def build_sf_networks(checkpoint: Checkpoint, device: str = "cpu") -> tuple[torch.nn.Module, torch.nn.Module]:
    from forge.adapt.finetune import load_sf_weights
    from forge.prior import Actor, SuccessorFeatures

    shapes = checkpoint.meta.get("networks")
    if not shapes:
        raise ForgeError("this checkpoint does not record its network sizes; it was not written by FORGE's fine-tuner")
    actor = Actor(**shapes["actor"]).to(device)
    sf = SuccessorFeatures(**shapes["sf"]).to(device)
    load_sf_weights(actor, sf, Checkpoint(checkpoint.kind, {k: v.to(device) for k, v in checkpoint.tensors.items()}, checkpoint.meta))
    return actor.eval(), sf.eval()


def load_policy(checkpoint: Checkpoint, task: TaskSpec, device: str = "cpu") -> Policy:
    """A deterministic policy ``obs -> env action`` for a FORGE or SB3-SAC checkpoint."""
    saved_task = checkpoint.meta.get("task")
    if saved_task and saved_task != task.name:
        embodiment = checkpoint.meta.get("embodiment")
        if embodiment and embodiment != task.embodiment:
            raise ForgeError(f"checkpoint was trained on {saved_task!r} ({embodiment}); it cannot act in {task.name!r} ({task.embodiment})")
    if checkpoint.kind == "sb3-sac":
        from forge.adapt.sac import sac_policy_from_checkpoint

        return sac_policy_from_checkpoint(task, checkpoint, device)
    if checkpoint.kind != "forge-sf":
        raise ForgeError(f"unknown checkpoint kind {checkpoint.kind!r}")
    actor, _ = build_sf_networks(checkpoint, device)
    return skill_policy(actor, checkpoint.tensors["z_hat"].to(device), task, device)


def skill_policy(actor: torch.nn.Module, z_hat: torch.Tensor, task: TaskSpec, device: str = "cpu") -> Policy:
    """mu(s, z_hat) without noise, rescaled to the task's action box."""
    from forge.adapt.finetune import ActionScale

    env = task.make_env()
    scale = ActionScale(env.action_space)
    env.close()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            o = torch.as_tensor(obs, dtype=torch.float32, device=device)[None]
            return scale.to_env(actor(o, z_hat[None])[0].cpu().numpy())

    return act


def resolve_checkpoint_dir(path: str) -> "Path":
    """A checkpoint folder from a checkpoint, an individual's folder, or a run (its fittest individual)."""
    from pathlib import Path

    p = Path(path)
    if (p / "state.json").is_file():  # a run directory: take the fittest individual
        from forge.evolution.store import RunStore

        store = RunStore(p)
        best = store.best()
        if best is None:
            raise ForgeError(f"run {p} has no successful individual yet, so there is no policy to load")
        p = store.ind(best[0])
    if (p / "checkpoint").is_dir():
        p = p / "checkpoint"
    return p


def policy_from_any(path: str, task: TaskSpec, device: str = "cpu") -> tuple[Policy, dict[str, Any]]:
    """Load a policy from a checkpoint folder, an individual's folder or a run directory."""
    p = resolve_checkpoint_dir(path)
    ckpt = Checkpoint.load(p, device)
    return load_policy(ckpt, task, device), ckpt.meta
