"""HILP temporal-distance features.

Two feature nets φ_1, φ_2 (one ensemble) define goal-conditioned values V_k(s, g) = -‖φ_k(s) - φ_k(g)‖.
With reward -1 per step until the goal (0 at it) and discount γ, the optimal V is a monotone
function of the number of steps from s to g, so ‖φ(s) - φ(g)‖ learns a temporal distance and φ an
embedding in which "how far apart in time" is Euclidean length. Training is expectile regression of
V toward r + γ V̄(s', g) with Polyak-averaged targets; expectile 0.5 is plain regression on the
data's own behaviour, higher values lean towards the shortest paths the data contains.

No value of this reward can lie below -1/(1-γ) (a goal never reached), so the bootstrapped V̄ is
clipped there (``bound_targets``). Without it, a distance the network overshoots feeds its own
target: on a humanoid buffer of long, slowly varying episodes the same-episode errors fed each other
until the loss grew 800,000-fold in 10,000 steps (benchmarks/RESULTS.md, "One prior per body").
"""

from __future__ import annotations

import copy

import torch

from forge.prior.networks import FeatureNet, make_adam, polyak


def expectile_loss(adv: torch.Tensor, diff: torch.Tensor, expectile: float, kind: str = "mse") -> torch.Tensor:
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)
    if kind == "huber":  # the squared error within one step of distance, growing linearly beyond it
        a = diff.abs()
        return (weight * torch.where(a < 1.0, diff.pow(2), 2.0 * a - 1.0)).mean()
    return (weight * diff.pow(2)).mean()


class HILP(torch.nn.Module):
    """The φ pair, its targets, the optimiser and the running feature mean μ."""

    def __init__(self, obs_dim: int, feature_dim: int, hidden: int, lr: float, tau: float, gamma: float,
                 expectile: float, mean_momentum: float, bound_targets: bool = True, loss: str = "mse",
                 columns: list[int] | None = None):
        super().__init__()
        self.value_floor = -1.0 / (1.0 - gamma)
        """The least value a state-goal pair can have: -1 per step, for ever."""
        self.bound_targets = bound_targets
        self.loss = loss
        """``mse`` (expectile regression) or ``huber`` (expectile-weighted Huber: a TD error beyond one
        step of distance pulls linearly, so a few large errors cannot dominate the features)."""
        self.phi = FeatureNet(obs_dim, feature_dim, hidden, n_nets=2, columns=columns)
        self.phi_target = copy.deepcopy(self.phi).requires_grad_(False)
        self.opt = make_adam(self.phi.parameters(), lr)
        self.tau, self.gamma, self.expectile, self.momentum = tau, gamma, expectile, mean_momentum
        self.register_buffer("mean", torch.zeros(feature_dim))
        self.mean_initialised = False

    def set_normaliser(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        self.phi.set_normaliser(loc, scale)
        self.phi_target.set_normaliser(loc, scale)

    @staticmethod
    def value(phi_s: torch.Tensor, phi_g: torch.Tensor) -> torch.Tensor:
        return -torch.sqrt((phi_s - phi_g).pow(2).sum(-1).clamp_min(1e-6))

    def update(self, obs: torch.Tensor, next_obs: torch.Tensor, goals: torch.Tensor, at_goal: torch.Tensor) -> dict[str, torch.Tensor]:
        """One step. ``at_goal`` is 1.0 where the goal row is the transition's own row (reward 0, no bootstrap).

        Returns detached tensors (not floats) so the caller decides when to pay for a device sync.
        """
        reward = at_goal - 1.0
        mask = 1.0 - at_goal
        b = obs.shape[0]
        with torch.no_grad():
            if self.expectile == 0.5:  # symmetric weights: the advantage's sign is not needed
                tg = self.phi_target(torch.cat([next_obs, goals], 0))  # (2, 2B, d)
                next_v = self._bounded(self.value(tg[:, :b], tg[:, b:]))  # (2, B)
                adv = torch.zeros_like(reward)
            else:
                tg = self.phi_target(torch.cat([next_obs, obs, goals], 0))  # (2, 3B, d)
                next_v = self._bounded(self.value(tg[:, :b], tg[:, 2 * b :]))
                v_t = self._bounded(self.value(tg[:, b : 2 * b], tg[:, 2 * b :])).mean(0)
                adv = reward + self.gamma * mask * next_v.min(0).values - v_t
            q_k = reward + self.gamma * mask * next_v  # (2, B)
        cur = self.phi(torch.cat([obs, goals], 0))
        v = self.value(cur[:, :b], cur[:, b:])  # (2, B)
        loss = expectile_loss(adv.unsqueeze(0).expand_as(v), q_k - v, self.expectile, self.loss) * 2.0
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        polyak(self.phi_target, self.phi, self.tau)
        with torch.no_grad():
            batch_mean = cur[0, :b].detach().mean(0)
            if not self.mean_initialised:
                self.mean.copy_(batch_mean)
                self.mean_initialised = True
            else:
                self.mean.lerp_(batch_mean, self.momentum)
        v = v.detach()
        return {"phi_loss": loss.detach(), "v_mean": v.mean(), "v_min": v.min()}

    def _bounded(self, v: torch.Tensor) -> torch.Tensor:
        return v.clamp_min(self.value_floor) if self.bound_targets else v

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Centred features φ̃ = φ_1(s) - μ, without gradient."""
        with torch.no_grad():
            return self.phi.forward_member(obs, 0) - self.mean
