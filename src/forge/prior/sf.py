"""The successor-feature agent: actor μ(s, z) and twin ψ(s, a, z) trained on φ̃.

ψ(s, a, z) estimates E[Σ_t γ^t φ̃(s_{t+1})] under μ(·, z), so for any reward linear in the features,
r = φ̃ᵀw, Q(s, a) = ψ(s, a, z)ᵀw; the actor maximises ψᵀz, i.e. it learns, for every z, the policy
that is good for the reward φ̃ᵀz. Skills z are drawn half uniformly on the √d-sphere (coverage of all
directions) and half goal-directed, z ∝ Σ⁺φ̃(s) for a buffer state s (the least-squares skill of
"be at s"), which concentrates learning on directions the data can express.
"""

from __future__ import annotations

import copy
import math

import torch

from forge.prior.networks import (
    Actor, SuccessorFeatures, actor_only_step, make_adam, polyak, sf_td_targets, smoothed_target_action,
)


def sphere(n: int, d: int, device: torch.device | str, generator: torch.Generator | None = None) -> torch.Tensor:
    z = torch.randn(n, d, device=device, generator=generator)
    return math.sqrt(d) * torch.nn.functional.normalize(z, dim=-1)


class SFAgent(torch.nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, z_dim: int, hidden: int, lr: float, tau: float, gamma: float,
                 noise_std: float, noise_clip: float, actor_every: int, bc_alpha: float = 2.5):
        super().__init__()
        self.z_dim = z_dim
        self.actor = Actor(obs_dim, act_dim, z_dim, hidden)
        self.sf = SuccessorFeatures(obs_dim, act_dim, z_dim, hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.sf_target = copy.deepcopy(self.sf).requires_grad_(False)
        self.actor_opt = make_adam(self.actor.parameters(), lr)
        self.sf_opt = make_adam(self.sf.parameters(), lr)
        self.tau, self.gamma, self.noise_std, self.noise_clip, self.actor_every = tau, gamma, noise_std, noise_clip, actor_every
        # Pretraining is offline: without a pull towards the buffer's actions the actor climbs into
        # actions where psi extrapolates badly, and downstream fine-tuning inherits an exploited critic
        # and a stuck actor. TD3+BC's normalised behaviour-cloning term keeps both usable.
        self.bc_alpha = bc_alpha
        self.updates = 0

    def set_normaliser(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        for m in (self.actor, self.sf, self.actor_target, self.sf_target):
            m.set_normaliser(loc, scale)

    def sample_z(self, feats: torch.Tensor, cov_pinv: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Half uniform on the √d-sphere, half √d·normalize(Σ⁺ φ̃(s_perm)) from a shuffled batch."""
        n, d = feats.shape
        z = sphere(n, d, feats.device, generator)
        half = n // 2
        perm = torch.randperm(n, device=feats.device, generator=generator)[:half]
        goal_z = feats[perm] @ cov_pinv
        z[:half] = math.sqrt(d) * torch.nn.functional.normalize(goal_z, dim=-1)
        return z

    def update(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor, not_done: torch.Tensor,
               next_feats: torch.Tensor, z: torch.Tensor, train_actor: bool = True,
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """One TD step on ψ (target φ̃(s') + γ(1-done) ψ̄(s', a', z) of the twin with smaller ψ̄ᵀz) and,
        every ``actor_every`` calls, one actor step maximising min_k ψ_kᵀz; then Polyak targets."""
        with torch.no_grad():
            a2 = smoothed_target_action(self.actor_target, next_obs, z, self.noise_std, self.noise_clip, generator)
            target = sf_td_targets(self.sf_target(next_obs, a2, z), next_feats, not_done, self.gamma, z).psi
        psi = self.sf.psi(obs, act, z)
        sf_loss = (psi - target.unsqueeze(0)).pow(2).mean() * psi.shape[0]
        self.sf_opt.zero_grad(set_to_none=True)
        sf_loss.backward()
        self.sf_opt.step()
        self.updates += 1
        out = {"sf_loss": sf_loss.detach()}
        if train_actor and self.updates % self.actor_every == 0:
            a = self.actor(obs, z)
            q = (self.sf.psi(obs, a, z) * z).sum(-1).min(0).values
            actor_loss = -q.mean()
            if self.bc_alpha > 0:
                lam = self.bc_alpha / q.abs().mean().detach().clamp_min(1e-6)
                bc = (a - act).pow(2).mean()
                actor_loss = lam * actor_loss + bc
                out["bc_loss"] = bc.detach()
            actor_only_step(self.actor_opt, actor_loss, list(self.actor.parameters()))
            polyak(self.actor_target, self.actor, self.tau)
            out["actor_loss"] = actor_loss.detach()
        polyak(self.sf_target, self.sf, self.tau)
        return out
