"""Which networks a fine-tuning hands back: its last ones, or earlier ones that scored better.

Fine-tuning follows the candidate's reward, and the reward is not the fitness: on some bodies the
start already does what the fitness asks and the reward's gradient leads away from it (Ant's
zero-shot walk, docs/adapt.md "Keeping the best networks"), on others an early lead fades by the end
of the budget. :class:`KeepBest` scores the networks by the task fitness of the training episodes
they collected, which costs no env step, and returns an earlier copy only when its episodes scored
better than the most recent ones.

The networks are copied at the start of every training episode. With ``window = k`` the copy taken
at the start of episode i is scored by the mean fitness of episodes i .. i + k - 1 (the episodes it
and the next few updates collected, with exploration noise). At the end the last complete window
stands for the final networks: an earlier copy is returned only when its score is strictly higher.

Noisy training episodes do not always rank the deterministic policy that evaluation runs (on Ant the
copies they chose walked far with noise and little without). :class:`ProbingKeepBest` scores copies
with the copy itself instead: every ``every`` env steps the next ``k`` training episodes are acted by a
frozen copy of the networks, deterministically, and their mean fitness is that copy's score. Those
episodes are part of the budget (their transitions train the learner like any other), so probing
costs no extra env step either; what it costs is the exploration noise of those episodes.

One short probe per copy is itself noisy: copies that differ by less than a probe can tell apart are
ranked by chance, and the newest of them is returned. ``margin`` makes the copy held so far (first
of all the start) stay unless a later copy scores more than ``margin`` above it, so a copy has to be
clearly better, not merely luckier on its probe, to replace it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Snapshot:
    """Copies of the networks and the skill taken at the start of one training episode."""

    env_steps: int  # env steps taken before the episode began
    state: Any  # whatever the fine-tuner needs to restore itself (opaque here)


class Scoreboard:
    """What both keepers share: the copies scored so far, the best and the newest of them, and the
    summary the metrics record. Subclasses decide which copies are scored and by what.

    ``copy_state`` takes a snapshot of the learner's networks, so the caller decides what a restore
    needs. Pure bookkeeping: no env, no torch.
    """

    ties_to_newest = False
    """Which of equally scored snapshots is the best one: the oldest unless a subclass says otherwise."""

    def __init__(self, window: int, copy_state: Callable[[], Any], margin: float = 0.0):
        if window < 1:
            raise ValueError(f"the window must be at least one episode, got {window}")
        if not margin >= 0:
            raise ValueError(f"the margin must be 0 or more, got {margin}")
        self.window = int(window)
        self.margin = float(margin)
        self.copy_state = copy_state
        self.best: Snapshot | None = None
        self.best_score = -np.inf
        self.last: Snapshot | None = None
        self.last_score = -np.inf
        self.scores: list[dict[str, float]] = []

    def _scored(self, snapshot: Snapshot, score: float) -> None:
        self.scores.append({"env_steps": snapshot.env_steps, "score": score})
        self.last, self.last_score = snapshot, score
        if self._replaces_best(score):
            self.best, self.best_score = snapshot, score

    def _replaces_best(self, score: float) -> bool:
        """Whether a newly scored copy takes the best one's place: above it by more than the margin, or
        with no margin at least level with it when ties go to the newest."""
        if self.margin > 0:
            return score > self.best_score + self.margin
        return score > self.best_score or (self.ties_to_newest and score == self.best_score)

    def summary(self, kept: Snapshot | None) -> dict[str, Any]:
        """What the metrics record: every score and which networks were returned."""
        return {
            "window": self.window,
            "scores": list(self.scores),
            "kept_from_env_steps": None if kept is None else kept.env_steps,
            "kept_score": None if kept is None else self.best_score,
            "last_score": None if self.last is None else self.last_score,
        }


class KeepBest(Scoreboard):
    """Scores episode-start snapshots by the fitness of the episodes that followed them (a copy is
    taken at every episode start)."""

    def __init__(self, window: int, copy_state: Callable[[], Any]):
        super().__init__(window, copy_state)
        self._pending: deque[Snapshot] = deque()  # snapshots whose window is not complete yet
        self._fitness: deque[float] = deque(maxlen=self.window)

    def episode_started(self, env_steps: int) -> None:
        self._pending.append(Snapshot(int(env_steps), self.copy_state()))

    def episode_ended(self, fitness: float) -> None:
        """A training episode ended with this fitness; the oldest pending window may now be complete."""
        self._fitness.append(float(fitness))
        if len(self._fitness) < self.window:
            return
        self._scored(self._pending.popleft(), float(np.mean(self._fitness)))

    def choice(self) -> Snapshot | None:
        """The earlier snapshot to return, or None to keep the final networks.

        The final networks are kept unless an earlier window scored strictly above the last complete
        one (the newest evidence about them); with no complete window there is nothing to compare."""
        if self.best is None or self.best is self.last or not self.best_score > self.last_score:
            return None
        return self.best


class ProbingKeepBest(Scoreboard):
    """Scores copies by deterministic episodes of the copy itself, one copy every ``every`` env steps.

    A probe begins with the first training episode that starts at or after 0, ``every``, 2 ``every``, ...
    env steps, so the starting networks are probed first. While :attr:`acting` is set the caller acts
    with the :attr:`probing` snapshot's networks and no noise, for the first ``steps`` steps of each of
    ``window`` episodes (``steps = 0``: whole episodes); the mean fitness of those parts scores the copy.
    Every copy returned is one that was probed: :meth:`choice` is the best score so far (the newest of
    equal ones), since the networks trained after the newest probe were never seen deterministically.
    """

    ties_to_newest = True  # of equally scored copies the newest trained longer

    def __init__(self, window: int, every: int, copy_state: Callable[[], Any], steps: int = 0,
                 final_at: int | None = None, margin: float = 0.0):
        super().__init__(window, copy_state, margin)
        if every < 1:
            raise ValueError(f"probes must be at least one env step apart, got {every}")
        if steps < 0:
            raise ValueError(f"a probe's steps must be 0 (whole episodes) or more, got {steps}")
        if final_at is not None and (steps < 1 or final_at < 0):
            raise ValueError(f"a final probe needs probe parts of a fixed length and a start at 0 or later, "
                             f"got steps={steps}, final_at={final_at}")
        self.every, self.steps = int(every), int(steps)
        self.next_at = 0
        self.final_at = final_at
        """The env step at which the last probe begins (the budget less ``window * steps``), or None: only
        the probes every ``every`` steps. The caller cuts the training episode running then
        (:meth:`final_due`) so the networks of the budget's end are probed too."""
        self.final_started = False
        self.probing: Snapshot | None = None  # the copy being scored, over its ``window`` episodes
        self.acting = False  # whether the current episode is still in its probe part
        self._probe_fitness: list[float] = []

    def final_due(self, env_steps: int) -> bool:
        """Whether the training episode running at ``env_steps`` is to be cut for the final probe: it is
        the final probe's start and no other probe is under way (one under way delays it to the next
        episode start, and :meth:`budget_ended` scores what it got)."""
        return self.final_at is not None and env_steps == self.final_at and self.probing is None

    def episode_started(self, env_steps: int) -> None:
        final = self.final_at is not None and not self.final_started and env_steps >= self.final_at
        if self.probing is None and (env_steps >= self.next_at or final):
            self.probing = Snapshot(int(env_steps), self.copy_state())
            self._probe_fitness = []
            self.final_started = self.final_started or final
            while self.next_at <= env_steps:
                self.next_at += self.every
        self.acting = self.probing is not None

    def next_part_now(self) -> bool:
        """Whether the episode whose probe part just ended is to be cut so the next part begins at once:
        so for the final probe, whose ``window`` parts must fit in the budget's last steps."""
        return self.final_started and self.probing is not None

    def budget_ended(self, fitness: Callable[[], float]) -> None:
        """With a final probe: the budget ran out during a probe (``fitness()`` scores the current
        episode's probe part so far), and the copy is scored by the parts it ran. Without a final probe,
        nothing: a probe the budget cuts short scores nothing, as it always has."""
        if self.final_at is None or self.probing is None:
            return
        if self.acting:
            self.acting = False
            self._probe_fitness.append(float(fitness()))
        if self._probe_fitness:
            snapshot, self.probing = self.probing, None
            self._scored(snapshot, float(np.mean(self._probe_fitness)))

    @property
    def probe_index(self) -> int:
        """Which of the ``window`` probe episodes of the current copy the current one is (0 first)."""
        return len(self._probe_fitness)

    def part_done(self, episode_steps: int) -> bool:
        """Whether the probe part of the current episode has run its ``steps`` (the caller then scores it
        with :meth:`probe_part_ended` and goes on with noise)."""
        return self.acting and self.steps > 0 and episode_steps >= self.steps

    def probe_part_ended(self, fitness: float) -> None:
        self.acting = False
        self._probe_fitness.append(float(fitness))
        if len(self._probe_fitness) == self.window:
            snapshot, self.probing = self.probing, None
            self._scored(snapshot, float(np.mean(self._probe_fitness)))

    def episode_ended(self, fitness: float) -> None:
        if self.acting:  # the episode ended inside its probe part: the whole episode scores it
            self.probe_part_ended(fitness)

    def choice(self) -> Snapshot | None:
        return self.best

    def summary(self, kept: Snapshot | None) -> dict[str, Any]:
        out = dict(super().summary(kept), probe_every=self.every, probe_steps=self.steps)
        if self.margin > 0:
            out["margin"] = self.margin
        if self.final_at is not None:
            out["final_probe_at"] = self.final_at
        return out
