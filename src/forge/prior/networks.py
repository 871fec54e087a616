"""Networks of the skill prior.

Twin networks (the two HILP feature nets, the twin successor-feature critics, the exploration
agent's twin critic) are one *ensemble* module whose weights carry a leading ensemble axis and run
as one batched matmul (``torch.baddbmm``). On two CPU cores this is what separates a usable learner
from a slow one (benchmarks/RESULTS.md): two separate modules cost two kernel launches per layer and twice the
Python overhead.

Every network owns a fixed observation normaliser (``obs_loc``/``obs_scale`` buffers, saved with the
weights). Pretraining sets it from buffer statistics; downstream code then passes raw observations
and gets the same outputs, because the normaliser travels inside the checkpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import torch
import torch.nn.functional as F
from torch import nn


def _orthogonal(weight: torch.Tensor, gain: float = 1.0) -> None:
    """Orthogonal init for (E, in, out) ensemble weights, one member at a time."""
    with torch.no_grad():
        for k in range(weight.shape[0]):
            w = torch.empty(weight.shape[2], weight.shape[1])
            nn.init.orthogonal_(w, gain=gain)
            weight[k].copy_(w.t())


class EnsembleLinear(nn.Module):
    """``E`` independent linear layers applied to an (E, B, in) batch in one ``baddbmm``."""

    def __init__(self, n: int, d_in: int, d_out: int, gain: float = 1.0):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, d_in, d_out))
        self.bias = nn.Parameter(torch.zeros(n, 1, d_out))
        _orthogonal(self.weight, gain)

    def forward(self, x: torch.Tensor, member: int | None = None, context: torch.Tensor | None = None) -> torch.Tensor:
        """(E, B, in) -> (E, B, out); with ``member`` only that member runs.

        ``context`` (k,) is an input shared by every row, standing for the last k input columns (x then
        has in - k columns). Its contribution is one vector-matrix product folded into the bias: the
        same result as concatenating it to every row, without B·k·out multiply-adds.
        """
        w, b = (self.weight, self.bias) if member is None else (self.weight[member : member + 1], self.bias[member : member + 1])
        if context is not None:
            k = context.shape[-1]
            b = torch.baddbmm(b, context.view(1, 1, k).expand(w.shape[0], 1, k), w[:, -k:, :])
            w = w[:, :-k, :]
        return torch.baddbmm(b, x, w)


class EnsembleLayerNorm(nn.Module):
    def __init__(self, n: int, dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n, 1, dim))
        self.bias = nn.Parameter(torch.zeros(n, 1, dim))

    def forward(self, x: torch.Tensor, member: int | None = None) -> torch.Tensor:
        w, b = (self.weight, self.bias) if member is None else (self.weight[member : member + 1], self.bias[member : member + 1])
        return torch.addcmul(b, F.layer_norm(x, x.shape[-1:]), w)


class EnsembleMLP(nn.Module):
    """in -> hidden (LayerNorm, tanh) -> hidden (ReLU) -> out, for ``n`` members at once.

    The LayerNorm + tanh input layer bounds the first activations whatever the input scale, which is
    what kept TD learning stable with γ = 0.98 in an early prototype (benchmarks/RESULTS.md).
    """

    def __init__(self, n: int, d_in: int, hidden: int, d_out: int, out_gain: float = 1.0):
        super().__init__()
        self.n = n
        self.l1 = EnsembleLinear(n, d_in, hidden)
        self.ln = EnsembleLayerNorm(n, hidden)
        self.l2 = EnsembleLinear(n, hidden, hidden, gain=math.sqrt(2))
        self.l3 = EnsembleLinear(n, hidden, d_out, gain=out_gain)

    def forward(self, x: torch.Tensor, member: int | None = None, context: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` is (B, in) (shared by every member) or (E, B, in); returns (E, B, out).

        With ``member`` set only that member runs (shape (1, B, out)), at 1/E of the cost. ``context``
        (k,) is an input shared by all rows (see :meth:`EnsembleLinear.forward`).
        """
        return self.l3(self.hidden(x, member, context), member)

    def hidden(self, x: torch.Tensor, member: int | None = None, context: torch.Tensor | None = None) -> torch.Tensor:
        """The last hidden layer's activations, (E, B, hidden)."""
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n if member is None else 1, -1, -1)
        h = torch.tanh(self.ln(self.l1(x, member, context), member))
        return F.relu(self.l2(h, member))


class _Normalised(nn.Module):
    def __init__(self, obs_dim: int):
        super().__init__()
        self.register_buffer("obs_loc", torch.zeros(obs_dim))
        self.register_buffer("obs_scale", torch.ones(obs_dim))

    def set_normaliser(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        with torch.no_grad():
            self.obs_loc.copy_(torch.as_tensor(loc, dtype=torch.float32))
            self.obs_scale.copy_(torch.as_tensor(scale, dtype=torch.float32).clamp_min(1e-3))

    def norm(self, obs: torch.Tensor) -> torch.Tensor:
        return ((obs - self.obs_loc) / self.obs_scale).clamp(-10.0, 10.0)


class FeatureNet(_Normalised):
    """HILP feature map φ: S -> R^d; with ``n_nets`` > 1 it holds that many independent φ's.

    ``forward`` returns (B, d) for one net and (n_nets, B, d) otherwise. With ``columns`` φ reads only
    those observation columns (after standardising the whole observation): temporal distance is then
    measured in, say, a body's joint positions and velocities alone, not in the derived quantities
    (inertias, contact forces) that many MuJoCo observations append. It takes the whole observation
    either way, so every caller stays the same.
    """

    def __init__(self, obs_dim: int, feature_dim: int = 50, hidden: int = 256, n_nets: int = 1,
                 columns: Sequence[int] | None = None):
        super().__init__(obs_dim)
        self.obs_dim, self.feature_dim, self.hidden, self.n_nets = obs_dim, feature_dim, hidden, n_nets
        self.columns = None if columns is None else [int(c) for c in columns]
        if self.columns is not None:
            if not self.columns or min(self.columns) < 0 or max(self.columns) >= obs_dim:
                raise ValueError(f"phi's input columns must be indices in [0, {obs_dim}), got {self.columns}")
            self.register_buffer("input_columns", torch.tensor(self.columns, dtype=torch.long), persistent=False)
        self.net = EnsembleMLP(n_nets, obs_dim if self.columns is None else len(self.columns), hidden, feature_dim)

    def inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """The standardised observation, narrowed to ``columns`` where they are set."""
        x = self.norm(obs)
        return x if self.columns is None else x.index_select(-1, self.input_columns)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(self.inputs(obs))
        return out[0] if self.n_nets == 1 else out

    def forward_member(self, obs: torch.Tensor, k: int = 0) -> torch.Tensor:
        """φ_k(obs) alone, (B, d)."""
        return self.net(self.inputs(obs), member=k)[0]

    def member(self, k: int) -> "FeatureNet":
        """A one-net copy of member ``k`` (what the prior keeps as φ)."""
        one = FeatureNet(self.obs_dim, self.feature_dim, self.hidden, 1, self.columns).to(self.obs_loc.device)
        src = self.state_dict()
        one.load_state_dict({key: (v[k : k + 1] if key.startswith("net.") else v) for key, v in src.items()})
        return one


class Actor(_Normalised):
    """Skill-conditioned deterministic policy μ(s, z) -> action in [-1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, z_dim: int, hidden: int = 256):
        super().__init__(obs_dim)
        self.obs_dim, self.act_dim, self.z_dim, self.hidden = obs_dim, act_dim, z_dim, hidden
        self.net = EnsembleMLP(1, obs_dim + z_dim, hidden, act_dim, out_gain=0.01)

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``z`` is (B, z_dim), one skill per row, or (z_dim,), one skill for the whole batch (the
        fine-tuning case, which skips the skill's share of the first layer's arithmetic)."""
        if z.dim() == 1:
            return torch.tanh(self.net(self.norm(obs), context=z)[0])
        return torch.tanh(self.net(torch.cat([self.norm(obs), z], dim=-1))[0])


class SFHeads(NamedTuple):
    """ψ (..., d) and the residual critic's value (...) of one successor-feature pass: named views of
    its packed output, which one ensemble matmul computes together."""

    psi: torch.Tensor
    residual: torch.Tensor


def sf_heads(out: torch.Tensor) -> SFHeads:
    """Split a :class:`SuccessorFeatures` output (or rows chosen from one) into ψ and the residual."""
    return SFHeads(out[..., :-1], out[..., -1])


class SuccessorFeatures(_Normalised):
    """Twin successor features ψ_k(s, a, z) ∈ R^d plus a scalar residual head, as one ensemble.

    ``forward`` returns (n_critics, B, z_dim + 1): columns ``[:z_dim]`` are ψ, the last column is the
    residual critic Q_res used only by downstream fine-tuning (its output weights start at zero, so a
    fresh head predicts 0 and pretraining losses never touch it).
    """

    def __init__(self, obs_dim: int, act_dim: int, z_dim: int, hidden: int = 256, n_critics: int = 2):
        super().__init__(obs_dim)
        self.obs_dim, self.act_dim, self.z_dim, self.hidden, self.n_critics = obs_dim, act_dim, z_dim, hidden, n_critics
        self.net = EnsembleMLP(n_critics, obs_dim + act_dim + z_dim, hidden, z_dim + 1)
        with torch.no_grad():
            self.net.l3.weight[:, :, -1].zero_()
            self.net.l3.bias[:, :, -1].zero_()

    def forward(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor, member: int | None = None) -> torch.Tensor:
        """(n_critics, B, z_dim + 1), or (1, B, z_dim + 1) for one ``member``.

        ``z`` is (B, z_dim) or (z_dim,) shared by the batch (cheaper, see :class:`Actor`)."""
        x, context = self._inputs(obs, action, z)
        return self.net(x, member, context)

    def value(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor, w: torch.Tensor,
              residual: bool = True) -> torch.Tensor:
        """Q_k = ψ_k(s, a, z)ᵀw (+ the residual head), (n_critics, B), for one shared skill ``z`` (z_dim,).

        Contracting the output layer with w first gives the same numbers as ``forward`` followed by
        ``@ w`` but replaces a hidden × (z_dim + 1) matmul with a hidden × 1 one; the actor step, which
        only needs Q, runs this.
        """
        x, context = self._inputs(obs, action, z)
        h = self.net.hidden(x, context=context)
        weights = torch.cat([w, w.new_ones(1) if residual else w.new_zeros(1)])
        out_w = self.net.l3.weight @ weights  # (E, hidden)
        out_b = self.net.l3.bias @ weights  # (E, 1)
        return torch.baddbmm(out_b.unsqueeze(-1), h, out_w.unsqueeze(-1))[..., 0]

    def _inputs(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor):
        if z.dim() == 1:
            return torch.cat([self.norm(obs), action], dim=-1), z
        return torch.cat([self.norm(obs), action, z], dim=-1), None

    def heads(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> SFHeads:
        """``forward`` split into ψ (n_critics, B, z_dim) and the residual (n_critics, B)."""
        return sf_heads(self(obs, action, z))

    def psi(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.heads(obs, action, z).psi


class Critic(_Normalised):
    """Twin scalar Q(s, a) for the exploration agent (one ensemble)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256, n_critics: int = 2):
        super().__init__(obs_dim)
        self.net = EnsembleMLP(n_critics, obs_dim + act_dim, hidden, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self.norm(obs), action], dim=-1))[..., 0]


class PlainActor(_Normalised):
    """Deterministic policy π(s) of the exploration agent."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256):
        super().__init__(obs_dim)
        self.net = EnsembleMLP(1, obs_dim, hidden, act_dim, out_gain=0.01)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(self.norm(obs))[0])


@torch.no_grad()
def polyak(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau source, for every parameter, in one fused call."""
    polyak_params(list(target.parameters()), list(source.parameters()), tau)


def polyak_params(target: list[torch.Tensor], source: list[torch.Tensor], tau: float) -> None:
    """:func:`polyak` on parameter lists gathered once (the fine-tuner's per-step hot path)."""
    with torch.no_grad():
        torch._foreach_lerp_(target, source, tau)


# --- the pieces of a successor-feature TD step that pretraining and fine-tuning share ---------------
def twin_min_rows(outputs: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``outputs`` (2, B, k) of twin heads and their values (2, B): per row, the whole output of the
    twin whose value is smaller (TD3's clipped double-Q, applied to every output of that twin)."""
    pick = values.argmin(0).view(1, -1, 1).expand(1, -1, outputs.shape[-1])
    return outputs.gather(0, pick)[0]


def smoothed_target_action(actor_target: nn.Module, next_obs: torch.Tensor, z: torch.Tensor, noise_std: float,
                           noise_clip: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """TD3's target action a' = clip(mu_target(s', z) + clip(noise)), the action psi's target is read at."""
    action = actor_target(next_obs, z)
    noise = torch.randn(action.shape, device=action.device, generator=generator)
    return (action + (noise * noise_std).clamp_(-noise_clip, noise_clip)).clamp_(-1.0, 1.0)


@dataclass
class TDTargets:
    """What one successor-feature TD step regresses onto, for a batch of B transitions."""

    psi: torch.Tensor
    """(B, d): phi~(s') + gamma (1 - done) psi_target(s', a') of the pessimistic twin."""
    residual: torch.Tensor | None = None
    """(B,): (r - phi~(s')^T z) + gamma (1 - done) Q_res,target(s', a'); with a reward and a residual head."""
    q: torch.Tensor | None = None
    """(B,): r + gamma (1 - done) Q_target(s', a'), the TD target of the value the actor follows; with a reward."""


def sf_td_targets(target_out: torch.Tensor, next_feats: torch.Tensor, not_done: torch.Tensor, gamma: float,
                  z: torch.Tensor, reward: torch.Tensor | None = None, residual: bool = False) -> TDTargets:
    """The TD targets of twin successor features (pretraining) or of psi plus a residual critic (fine-tuning).

    ``target_out`` (2, B, d + 1) is the target twin's output at (s', a'); ``z`` is one skill per row
    (B, d) or one for the batch (d,). Per row the twin with the smaller value psi^T z (plus Q_res
    with ``residual``) supplies every target, TD3's clipped double-Q applied to every output.
    Pretraining passes no reward: psi alone is learned. Fine-tuning passes the candidate reward r.
    """
    target = sf_heads(target_out)
    values = target.psi @ z if z.dim() == 1 else (target.psi * z).sum(-1)
    if residual:
        values = values + target.residual
    chosen = sf_heads(twin_min_rows(target_out, values))
    discount = gamma * not_done
    targets = TDTargets(psi=next_feats + discount[:, None] * chosen.psi)
    if reward is not None:
        res_next = chosen.residual if residual else 0.0
        if residual:
            targets.residual = (reward - next_feats @ z) + discount * res_next
        targets.q = reward + discount * (chosen.psi @ z + res_next)
    return targets


def actor_only_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, params: list[torch.Tensor]) -> None:
    """One optimiser step on ``params`` (the actor's) from ``loss``, which also depends on psi: only the
    actor's gradients are computed, psi's would be computed and thrown away."""
    grads = torch.autograd.grad(loss, params)
    for p, g in zip(params, grads):
        p.grad = g
    optimizer.step()


def make_adam(params, lr: float) -> torch.optim.Optimizer:
    """Adam with the fastest implementation this torch offers for the parameters' device."""
    params = list(params)
    for kwargs in ({"fused": True}, {"foreach": True}, {}):
        try:
            return torch.optim.Adam(params, lr=lr, **kwargs)
        except (RuntimeError, TypeError, ValueError):
            continue
    return torch.optim.Adam(params, lr=lr)
