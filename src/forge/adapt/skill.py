"""Closed-form skill inference: which skill z makes phi~(s')^T z best match a reward?

z* = argmin ||Phi z - r||^2 + lambda ||z||^2 over a relabeled subset of the prior's buffer. The actor
and successor features are conditioned on the direction z_hat = sqrt(d) z*/||z*|| (the sphere they were
pretrained on), while values use the unnormalised z* so they stay in reward units.

With ``intercept=True`` the fit is r ~ Phi z + b. The features are centred (phi~ = phi - mu) and most
rewards are not, so without b the mean reward has to be imitated by some direction of z*, which
tilts the skill the actor is conditioned on. b is a constant per step: it shifts every value by
b / (1 - gamma) and changes no action, so only z* reaches the networks (the residual critic still
learns r - phi~^T z*, b included).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class SkillFit:
    z: torch.Tensor  # (d,) unnormalised least-squares solution
    z_hat: torch.Tensor  # (d,) sqrt(d) * z / ||z||
    r2: float  # fraction of reward variance the linear fit explains
    gram: torch.Tensor  # Phi^T Phi (d, d), kept so online rows can be added without refitting from scratch
    moment: torch.Tensor  # Phi^T r (d,)
    count: int
    r_sum: float = 0.0  # sum of r and of r^2: with gram and moment, the exact R^2 over every row so far
    r_sq_sum: float = 0.0
    intercept: bool = False  # gram and moment then carry a trailing constant feature
    bias: float = 0.0  # b of r ~ phi~^T z + b (0 without an intercept)

    def to_dict(self) -> dict:
        return {"r2": self.r2, "z_norm": float(self.z.norm()), "rows": self.count, "bias": self.bias}


def normalize_skill(z: torch.Tensor) -> torch.Tensor:
    d = z.shape[-1]
    norm = z.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return np.sqrt(d) * z / norm


def solve_skill(gram: torch.Tensor, moment: torch.Tensor, count: int, ridge: float, free: int = 0) -> torch.Tensor:
    """Ridge solution from sufficient statistics; the ridge is relative to the mean feature energy.

    The last ``free`` coordinates (an intercept) are not shrunk.
    """
    n = gram.shape[0]
    d = n - free
    scale = float(torch.trace(gram[:d, :d])) / max(d, 1)
    diag = torch.zeros(n, dtype=gram.dtype, device=gram.device)
    diag[:d] = ridge * max(scale, 1e-12)
    if free:
        diag[d:] = 1e-12 * max(count, 1)  # keeps the solve regular when there are no rows yet
    return torch.linalg.solve(gram + torch.diag(diag), moment)


def fit_skill(features: torch.Tensor, rewards: torch.Tensor, ridge: float = 1e-6, intercept: bool = False) -> SkillFit:
    """Least-squares skill for ``rewards`` (N,) on ``features`` (N, d), in float64 for a stable solve."""
    phi, r = _as64(features, rewards)
    n = phi.shape[1] + int(intercept)
    empty = SkillFit(
        z=torch.zeros(phi.shape[1], dtype=features.dtype, device=features.device),
        z_hat=torch.zeros(phi.shape[1], dtype=features.dtype, device=features.device),
        r2=0.0,
        gram=torch.zeros(n, n, dtype=torch.float64, device=phi.device),
        moment=torch.zeros(n, dtype=torch.float64, device=phi.device),
        count=0,
        intercept=intercept,
    )
    return refit_skill(empty, features, rewards, ridge)


def refit_skill(fit: SkillFit, extra_features: torch.Tensor, extra_rewards: torch.Tensor, ridge: float) -> SkillFit:
    """Add rows (e.g. online transitions since the last fit) and re-solve, reusing the cached Gram matrix."""
    phi, r = _as64(extra_features, extra_rewards)
    d = phi.shape[1]
    if fit.intercept:
        phi = torch.cat([phi, torch.ones(phi.shape[0], 1, dtype=phi.dtype, device=phi.device)], dim=1)
    gram = fit.gram + phi.T @ phi
    moment = fit.moment + phi.T @ r
    count = fit.count + phi.shape[0]
    r_sum = fit.r_sum + float(r.sum())
    r_sq_sum = fit.r_sq_sum + float((r * r).sum())
    sol = solve_skill(gram, moment, count, ridge, free=int(fit.intercept))
    sse = r_sq_sum - 2.0 * float(sol @ moment) + float(sol @ gram @ sol)
    sst = r_sq_sum - r_sum**2 / max(count, 1)
    r2 = 1.0 - sse / sst if sst > 1e-12 else 0.0
    z32 = sol[:d].to(extra_features.dtype)
    return SkillFit(z=z32, z_hat=normalize_skill(z32), r2=float(r2), gram=gram, moment=moment, count=int(count),
                    r_sum=r_sum, r_sq_sum=r_sq_sum, intercept=fit.intercept, bias=float(sol[d]) if fit.intercept else 0.0)


def skill_r2(fit: SkillFit, features: torch.Tensor, rewards: torch.Tensor) -> float | None:
    """R^2 of ``fit``'s skill (and intercept) over other rows than those it was fitted on: how much of
    the reward's variance there ``phi~^T z* + b`` explains (None with fewer than two rows or constant rewards)."""
    phi, r = _as64(features, rewards)
    if r.shape[0] < 2:
        return None
    residual = r - (phi @ fit.z.to(torch.float64) + fit.bias)
    sst = float(((r - r.mean()) ** 2).sum())
    return 1.0 - float((residual**2).sum()) / sst if sst > 1e-12 else None


def task_state_fit(fit: SkillFit, features: torch.Tensor, rewards: torch.Tensor, in_task: torch.Tensor,
                   ridge: float) -> dict[str, float | int | None]:
    """The skill fit seen from the rows that start in the task's own states (``in_task``): how many they
    are, the R^2 of ``fit`` over them, and the R^2 a fit on them alone reaches. A prior's buffer covers
    states some of its tasks never visit (a humanoid on the floor), and the R^2 over every row then says
    more about those states than about the task's; these two say how well the features express the
    reward where the task's episodes are, and how much of that the skill in use keeps."""
    rows = int(in_task.sum())
    phi, r = features[in_task], rewards[in_task]
    alone = fit_skill(phi, r, ridge, intercept=fit.intercept) if rows >= 2 else None
    return {"task_rows": rows, "r2_task_states": skill_r2(fit, phi, r),
            "r2_task_fit": skill_r2(alone, phi, r) if alone is not None else None}


def _as64(features: torch.Tensor, rewards: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    phi = features.to(torch.float64)
    r = rewards.to(torch.float64).reshape(-1)
    if phi.shape[0] != r.shape[0]:
        raise ValueError(f"{phi.shape[0]} feature rows but {r.shape[0]} rewards")
    return phi, r
