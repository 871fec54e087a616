"""n-step returns over the fine-tuning ring buffer (``AdaptConfig.n_step``).

A one-step target carries a reward one step back per update; on a body that falls within 100 steps
the value of staying up has to travel that far back through the critic before the actor sees it.
Summing n rewards (here n successor features phi~ and n rewards, so psi and the residual critic both get
their n-step targets) carries it n steps at once, biased by the exploration noise of the steps summed.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import torch


class EpisodeRows(Protocol):
    """What :func:`n_step_rows` reads: a ring buffer of rows in the order they were written
    (``forge.adapt.finetune.OnlineBuffer``, which imports this module, so it is named by its shape)."""

    capacity: int
    next_obs: torch.Tensor
    phi_next: torch.Tensor
    reward: torch.Tensor
    not_done: torch.Tensor
    ends: torch.Tensor  # 1.0 where an episode ended (terminated or cut) at this row

    @property
    def pos(self) -> int: ...


class NStepRows(NamedTuple):
    """The n-step quantities of sampled rows: bootstrap from ``next_obs`` with weight ``discount``."""

    next_obs: torch.Tensor  # (B, obs) the state after the last row summed
    phi_next: torch.Tensor  # (B, d) sum over k < m of gamma^k phi~(s_{t+k+1})
    reward: torch.Tensor  # (B,) sum over k < m of gamma^k r_{t+k}
    discount: torch.Tensor  # (B,) gamma^m, or 0 where the last row summed terminated
    steps: torch.Tensor  # (B,) m, the rows summed (n, or fewer at an episode's end or the newest row)


def n_step_rows(buffer: EpisodeRows, idx: torch.Tensor, n: int, gamma: float) -> NStepRows:
    """Sum up to ``n`` rows from each of ``idx`` forward in time, stopping after a row that ended its
    episode and at the newest row written (rows the ring has not reached yet, or that hold an older
    lap's data, are never read)."""
    capacity = buffer.capacity
    ahead = (buffer.pos - 1 - idx) % capacity  # rows written after idx
    offsets = torch.arange(n, device=idx.device)
    rows = (idx[:, None] + offsets) % capacity  # (B, n)
    ended = buffer.ends[rows]  # (B, n)
    # row k is summed when it exists and no earlier row of the n ended its episode
    before_end = torch.cumprod(torch.cat([torch.ones_like(ended[:, :1]), 1.0 - ended[:, :-1]], dim=1), dim=1)
    take = before_end * (offsets[None, :] <= ahead[:, None]).to(ended.dtype)
    weights = take * gamma ** offsets.to(ended.dtype)[None, :]
    steps = take.sum(1)
    last = rows.gather(1, (steps.long() - 1)[:, None])[:, 0]
    return NStepRows(
        next_obs=buffer.next_obs.index_select(0, last),
        phi_next=(weights[:, :, None] * buffer.phi_next[rows]).sum(1),
        reward=(weights * buffer.reward[rows]).sum(1),
        discount=gamma ** steps * buffer.not_done.index_select(0, last),
        steps=steps,
    )
