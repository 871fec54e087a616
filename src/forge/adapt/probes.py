"""The fine-tuning loop's deterministic episodes, inside the budget.

Two things make the loop act without exploration noise for a while: a pose probe (:class:`PoseProbe`:
does the deterministic policy settle in a held pose, and what follows when noise pushes it out) and a
keep-best probe (:class:`SnapshotActor`: a frozen copy of the networks acts, so its fitness scores that
copy; ``forge.adapt.keep_best``). Both only decide how actions are chosen; the transitions train the
learner like any other (docs/adapt.md).
"""

from __future__ import annotations

import copy

import torch

from forge.adapt.keep_best import Snapshot


class SnapshotActor:
    """Acts with a snapshot's actor and skill, without noise, while a keep-best probe runs.

    One spare actor is loaded once per snapshot, so probing costs a state-dict copy per probe and
    the learner's own actor keeps training underneath."""

    def __init__(self, actor: torch.nn.Module):
        self.actor = copy.deepcopy(actor).requires_grad_(False)
        self.loaded: Snapshot | None = None

    def act(self, obs: torch.Tensor, snapshot: Snapshot) -> torch.Tensor:
        actor_state, _, fit = snapshot.state
        if self.loaded is not snapshot:
            self.actor.load_state_dict(actor_state)
            self.loaded = snapshot
        with torch.no_grad():
            return self.actor(obs[None], fit.z_hat[None])[0]


class PoseProbe:
    """When the training loop acts with the deterministic policy to look for a held pose.

    A probe begins with the first episode after every ``every`` env steps. It acts deterministically
    until the episode holds a pose (checked every :attr:`CHECK_EVERY` steps once ``window`` steps are
    in), then noise resumes from that pose for the rest of the episode; after ``2 * window`` steps
    without a hold the probe ends the same way. So the states the deterministic policy settles in, and
    what follows when it is pushed out of them, reach the critic as real transitions with their real
    rewards, instead of being values it extrapolates to."""

    CHECK_EVERY = 10

    def __init__(self, every: int, window: int):
        self.every, self.window = int(every), int(window)
        self.next_at = self.every
        self.active = False  # the first episode is never a probe: there is nothing learned to probe yet
        self.records: list[dict[str, int | bool]] = []

    def due_check(self, ep_len: int) -> bool:
        return ep_len >= self.window and ep_len % self.CHECK_EVERY == 0

    def observe(self, step: int, ep_len: int, held: bool) -> None:
        if held or ep_len >= 2 * self.window:
            self.records.append({"env_steps": step, "held": bool(held), "steps": ep_len})
            self.active = False

    def episode_ended(self, step: int, ep_len: int) -> None:
        """An episode ended; a probe running in it ends unheld, and the next one may start."""
        if self.active:
            self.records.append({"env_steps": step, "held": False, "steps": ep_len})
        self.active = self.every > 0 and step >= self.next_at
        if self.active:
            while self.next_at <= step:
                self.next_at += self.every
