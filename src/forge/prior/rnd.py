"""RND exploration: a TD3 agent that maximises random-network-distillation novelty.

The agent's reward for reaching s' is how badly a trained predictor imitates a frozen random target
network on s' (both fed the observation normalised by running statistics and clipped to ±5), divided
by the running std of that error so the reward scale stays put as the predictor improves. States seen
often become predictable and stop paying, which pushes the agent to new ones. The reward is
recomputed from the current predictor at update time (it is non-stationary by design).
"""

from __future__ import annotations

import torch
from torch import nn

from forge.prior.networks import make_adam


class RunningMeanStd(nn.Module):
    """Streaming mean/variance (parallel Welford update), kept as tensors."""

    def __init__(self, shape: tuple[int, ...] = (), eps: float = 1e-4):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("var", torch.ones(shape))
        self.register_buffer("count", torch.tensor(eps))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, *self.mean.shape).float()
        b_mean, b_var, b_n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_n
        self.mean += delta * b_n / total
        m2 = self.var * self.count + b_var * b_n + delta.pow(2) * self.count * b_n / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> torch.Tensor:
        return self.var.clamp_min(1e-8).sqrt()


def _mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, d_out))


class RND(nn.Module):
    """Predictor + frozen target; :meth:`reward` is the normalised prediction error."""

    def __init__(self, obs_dim: int, hidden: int = 256, out: int = 128, clip: float = 5.0, lr: float = 1e-4):
        super().__init__()
        self.clip = clip
        self.obs_rms = RunningMeanStd((obs_dim,))
        self.err_rms = RunningMeanStd(())
        self.predictor = _mlp(obs_dim, hidden, out)
        self.target = _mlp(obs_dim, hidden, out)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.opt = make_adam(self.predictor.parameters(), lr)

    def _inputs(self, obs: torch.Tensor) -> torch.Tensor:
        return ((obs - self.obs_rms.mean) / self.obs_rms.std).clamp(-self.clip, self.clip)

    def error(self, obs: torch.Tensor) -> torch.Tensor:
        x = self._inputs(obs)
        return (self.predictor(x) - self.target(x)).pow(2).mean(-1)

    @torch.no_grad()
    def reward(self, obs: torch.Tensor) -> torch.Tensor:
        """Intrinsic reward of each row: prediction error / running std of the error (not updated here)."""
        return self.error(obs) / self.err_rms.std

    def update(self, obs: torch.Tensor) -> torch.Tensor:
        """One predictor step on ``obs``; updates the error statistics; returns the batch's reward."""
        err = self.error(obs)
        loss = err.mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        e = err.detach()
        self.err_rms.update(e)
        return e / self.err_rms.std
