"""The offline designer: evolution operators on the reward program's syntax tree, no LLM needed.

It exists so that every part of FORGE can be run and tested on a laptop with no model server, and
so a run has a cheap, deterministic baseline designer. Generation 0 draws the task's starter
rewards in a seeded order (mutated copies once they are used up, so ``n`` proposals are always
distinct); later generations apply :mod:`forge.designers.mutation` and
:mod:`forge.designers.crossover`, which read programs with :mod:`forge.designers.program_ast`,
write them with :mod:`forge.designers.program_text`, and work on any program, more coarsely on
those that do not have the usual additive shape.

Each result must pass the reward package's check (static validation, and by default the trial run)
before it is returned; a draw that fails is discarded and another one made. The same seed, parent
and task always give the same output.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from forge.designers.base import (
    ParentInfo,
    Proposal,
    UsageCounter,
    check_count,
    empty_usage,
    provenance_header,
    seed_stream,
    stable_hash,
    strip_provenance,
)
from forge.designers.checks import Checker, checker_for, reward_error_types
from forge.designers.crossover import crossover_sources
from forge.designers.mutation import mutate_source
from forge.designers.program_ast import NoSite
from forge.designers.program_text import canonical_text
from forge.errors import ForgeError
from forge.tasks.spec import TaskSpec

log = logging.getLogger(__name__)


# ====================================================================== the designer


def load_starters(task: TaskSpec) -> list[tuple[str, str]]:
    """``(file stem, source)`` of the task's starter rewards, in file-name order."""
    folder = task.starter_dir
    files = sorted(folder.glob("*.py")) if folder is not None and folder.is_dir() else []
    if not files:
        where = str(folder) if folder is not None else "its data folder"
        raise ForgeError(
            f"task {task.name!r} has no starter rewards in {where}; add .py files with compute_reward there "
            "or use the LLM designer (--designer llm)"
        )
    return [(f.stem, f.read_text(encoding="utf-8")) for f in files]


def _draw_key(source: str) -> str:
    """The text that seeds a parent's draws. A program this designer wrote (it carries the ``# forge``
    header) is keyed on its rebuilt form, so the comments and layout that in-place edits keep never
    change a draw, and children keep the draws they had when every child was rebuilt whole; any other
    program (a starter, a file, an LLM reply) is keyed on its own text."""
    stripped = strip_provenance(source)
    if stripped == source:
        return source
    try:
        return canonical_text(stripped)
    except ForgeError:
        return stripped


@dataclass
class MutationDesigner:
    """The offline designer (see the module docstring). ``trial=False`` skips the child-process
    trial (static validation only), for callers that trial later or tests that make hundreds."""

    trial: bool = True
    sigma: float = 0.5
    max_draws: int = 25
    checker: Checker | None = None
    name: str = "mutate"
    usage: UsageCounter = field(default_factory=UsageCounter)

    def _check(self, source: str, task: TaskSpec) -> str:
        checker = self.checker if self.checker is not None else checker_for(self.trial)
        return checker(source, task)

    def initial(self, task: TaskSpec, n: int, seed: int) -> list[Proposal]:
        n = check_count(n)
        starters = load_starters(task)
        rng = np.random.default_rng([stable_hash("forge-initial", task.name) & 0xFFFFFFFF, int(seed) & 0xFFFFFFFF])
        order: list[int] = []
        while len(order) < n:
            order += list(rng.permutation(len(starters)))
        proposals: list[Proposal] = []
        seen: set[str] = set()
        for i, idx in enumerate(order[:n]):
            stem, text = starters[idx]
            if i < len(starters):
                proposal = self._accept(task, text, f"starter reward {stem!r} from the task's library", "initial", (), seen)
            else:
                parent = ParentInfo(id=f"starter:{stem}", source=text)
                proposal = self._derive(task, [parent], "initial", seed, i, seen, prefix=f"starter {stem!r}, then ")
                proposal.parents = ()
            proposals.append(proposal)
        return proposals

    def mutate(self, task: TaskSpec, parent: ParentInfo, n: int, seed: int) -> list[Proposal]:
        seen: set[str] = {strip_provenance(parent.source).strip()}
        return [self._derive(task, [parent], "mutation", seed, i, seen) for i in range(check_count(n))]

    def crossover(self, task: TaskSpec, parents: Sequence[ParentInfo], n: int, seed: int) -> list[Proposal]:
        if len(parents) < 2:
            raise ValueError(f"crossover needs at least two parents, got {len(parents)}")
        seen: set[str] = {strip_provenance(p.source).strip() for p in parents}
        return [self._derive(task, list(parents), "crossover", seed, i, seen) for i in range(check_count(n))]

    # ------------------------------------------------------------ internals

    def _accept(self, task: TaskSpec, source: str, rationale: str, operator: str, parents: tuple[str, ...], seen: set[str]) -> Proposal:
        try:
            accepted = self._check(source, task)
        except reward_error_types() as exc:
            return Proposal("", rationale, operator, usage=empty_usage(), error=f"starter rejected: {exc}", parents=parents)
        seen.add(strip_provenance(accepted).strip())
        return Proposal(accepted, rationale, operator, usage=empty_usage(), parents=parents)

    def _derive(
        self, task: TaskSpec, parents: list[ParentInfo], operator: str, seed: int, index: int, seen: set[str], prefix: str = ""
    ) -> Proposal:
        ids = tuple(p.id for p in parents)
        key = "\x1e".join(_draw_key(p.source) for p in parents)
        rng = np.random.default_rng([
            stable_hash("forge-mutate", seed_stream(operator), key) & 0xFFFFFFFF, int(seed) & 0xFFFFFFFF, int(index),
        ])
        rejected = reward_error_types()
        last = "no draw was made"
        for _draw in range(self.max_draws):
            try:
                if operator == "crossover":
                    a, b = self._choose_pair(parents, rng)
                    source, what = crossover_sources(task, strip_provenance(a.source), strip_provenance(b.source), rng)
                    what = f"{what} (A = {a.id}, B = {b.id})"
                else:
                    source, what = mutate_source(strip_provenance(parents[0].source), rng, self.sigma)
            except (NoSite, ForgeError, RecursionError, ValueError) as exc:
                last = str(exc)
                continue
            body = source.strip()
            if body in seen:
                last = "the draw repeated an existing program"
                continue
            rationale = prefix + what
            text = provenance_header(f"forge {operator}: {rationale}") + source
            try:
                accepted = self._check(text, task)
            except rejected as exc:
                last = f"the result was rejected: {exc}"
                log.debug("offline %s draw rejected: %s", operator, exc)
                continue
            seen.add(body)
            return Proposal(accepted, rationale, operator, usage=empty_usage(), parents=ids)
        return Proposal(
            "", "", operator, usage=empty_usage(), parents=ids,
            error=f"no valid {operator} result in {self.max_draws} draws; the last failure: {last}",
        )

    @staticmethod
    def _choose_pair(parents: list[ParentInfo], rng: np.random.Generator) -> tuple[ParentInfo, ParentInfo]:
        """Two distinct parents; A (whose structure leads) is the fitter one when fitness is known."""
        i, j = (int(x) for x in rng.choice(len(parents), size=2, replace=False))
        a, b = parents[i], parents[j]
        fa = a.fitness if a.fitness is not None else -math.inf
        fb = b.fitness if b.fitness is not None else -math.inf
        if fb > fa:
            a, b = b, a
        return a, b
