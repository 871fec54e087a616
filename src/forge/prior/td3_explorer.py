"""The exploration agent: a lean TD3 learner (twin critic ensemble, delayed actor, target smoothing)
that maximises the RND novelty of :mod:`forge.prior.rnd`; :mod:`forge.prior.exploration` runs it."""

from __future__ import annotations

import copy

import torch
from torch import nn

from forge.prior.config import PriorConfig
from forge.prior.networks import Critic, PlainActor, make_adam, polyak


class TD3Explorer(nn.Module):
    """A lean TD3 learner (twin critic ensemble, delayed actor, target smoothing) on intrinsic reward."""

    def __init__(self, obs_dim: int, act_dim: int, config: PriorConfig):
        super().__init__()
        h = config.explore.hidden_dim
        self.cfg = config
        self.actor = PlainActor(obs_dim, act_dim, h)
        self.critic = Critic(obs_dim, act_dim, h)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = make_adam(self.actor.parameters(), config.explore.lr)
        self.critic_opt = make_adam(self.critic.parameters(), config.explore.lr)
        self.updates = 0

    def set_normaliser(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        for m in (self.actor, self.critic, self.actor_target, self.critic_target):
            m.set_normaliser(loc, scale)

    def update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, nxt: torch.Tensor, not_done: torch.Tensor) -> dict[str, float]:
        cfg = self.cfg
        with torch.no_grad():
            noise = (torch.randn_like(act) * cfg.noise_std).clamp(-cfg.noise_clip, cfg.noise_clip)
            a2 = (self.actor_target(nxt) + noise).clamp(-1.0, 1.0)
            q_next = self.critic_target(nxt, a2).min(0).values
            target = rew + cfg.explore.gamma * not_done * q_next
        q = self.critic(obs, act)
        critic_loss = (q - target.unsqueeze(0)).pow(2).mean() * q.shape[0]
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        if self.updates % cfg.actor_update_every == 0:
            actor_loss = -self.critic(obs, self.actor(obs)).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward(inputs=list(self.actor.parameters()))
            self.actor_opt.step()
            polyak(self.actor_target, self.actor, 0.005)
            polyak(self.critic_target, self.critic, 0.005)
        return {"critic_loss": float(critic_loss.detach())}
