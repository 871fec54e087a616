"""Chains of training stages over a finished run: the machinery behind ``forge replay`` and ``forge retrain-best``.

A chain trains a list of rewards one after another, each stage continuing the previous stage's
policy (the first starts from π0, or from scratch for SAC), and scores the policy after every stage
with the task's own fitness. Stages of one chain depend on each other; different chains do not, so
each round sends the next stage of every unfinished chain to the run's executor at once (serial,
or Ray across a cluster).

Each chain is stored like a run's individuals (``<study>/<chain>/individuals/s00/...``, written by
:class:`~forge.evolution.store.RunStore`), so a killed study resumes stage by stage: a stage with a
``result.json`` is never trained again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from forge.adapt.candidate import CandidateResult
from forge.adapt.sf_checkpoint import SF_KIND
from forge.evolution.config import RunConfig
from forge.evolution.store import RunStore
from forge.execution.jobs import CandidateJob, task_file_payload
from forge.io import atomic_write_json


@dataclass(frozen=True)
class Stage:
    reward_id: str  # the run individual whose reward this stage trains on
    source: str
    budget: int


@dataclass(frozen=True)
class Chain:
    name: str  # folder name, e.g. "forward-seed-0"
    seed: int
    stages: tuple[Stage, ...]
    learner: str
    meta: dict = dataclasses.field(default_factory=dict)

    def stage_id(self, k: int) -> str:
        return f"s{k:02d}"

    @property
    def group(self) -> str:
        """The name its scores are pooled under across seeds (the chain's name without its seed)."""
        return self.name.rsplit("-seed-", 1)[0]


@dataclass(frozen=True)
class ChainResult:
    chain: Chain
    fitness: tuple[float | None, ...]  # after each finished stage
    errors: tuple[str | None, ...]

    @property
    def final(self) -> float | None:
        return self.fitness[-1] if len(self.fitness) == len(self.chain.stages) else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.chain.name, "seed": self.chain.seed, "learner": self.chain.learner, **self.chain.meta,
            "stages": [{"reward_id": s.reward_id, "budget": s.budget, "fitness": f, "error": e}
                       for s, f, e in zip(self.chain.stages, self.fitness, self.errors)],
            "final_fitness": self.final,
            "group": self.chain.group,
            "total_env_steps": sum(s.budget for s in self.chain.stages),
        }


def chain_result(root: Path, chain: Chain) -> ChainResult:
    store = RunStore(root / chain.name)
    fitness, errors = [], []
    for k in range(len(chain.stages)):
        ident = chain.stage_id(k)
        if not store.has_result(ident):
            break
        r = store.read_result(ident)
        fitness.append(None if r.get("error") else float(r["fitness"]))
        errors.append(r.get("error"))
        if r.get("error"):
            break
    return ChainResult(chain, tuple(fitness), tuple(errors))


def stage_seed(chain_seed: int, k: int) -> int:
    from forge.evolution.planning import int_seed

    return int_seed(chain_seed, 10_000 + k, 0)  # a stream of its own, apart from the run's (generation, child) seeds


def run_chains(
    config: RunConfig,
    chains: Sequence[Chain],
    root: str | Path,
    *,
    executor: Any = None,
    on_stage: Callable[[Chain, int, CandidateResult], None] | None = None,
) -> list[ChainResult]:
    """Train every chain to its end (or its first failed stage); return what each reached."""
    from forge.evolution.assembly import build_executor

    root = Path(root)
    settings = config.job_settings()
    task_files = task_file_payload(config.task_files)
    owns = executor is None
    if owns:
        longest = max((s.budget for c in chains for s in c.stages), default=config.evolution.budget)
        executor = build_executor(config, budget=longest, uses_prior=any(c.learner == SF_KIND for c in chains))
    try:
        while True:
            jobs: list[tuple[CandidateJob, Chain, int]] = []
            for chain in chains:
                done = chain_result(root, chain)
                k = len(done.fitness)
                if k >= len(chain.stages) or any(done.errors):
                    continue
                store = RunStore(root / chain.name)
                init = store.checkpoint_bytes(chain.stage_id(k - 1)) if k else None
                stage = chain.stages[k]
                job = CandidateJob(
                    id=f"{chain.name}.{chain.stage_id(k)}", task=config.task, reward_source=stage.source,
                    budget=stage.budget, learner=chain.learner, seed=stage_seed(chain.seed, k), **settings,
                    init=init, uses_prior=chain.learner == SF_KIND, task_options=dict(config.task_options),
                    task_files=task_files)
                jobs.append((job, chain, k))
            if not jobs:
                break
            by_id = {job.id: (chain, k) for job, chain, k in jobs}

            def record(job: CandidateJob, result: CandidateResult) -> None:
                chain, k = by_id[job.id]
                store = RunStore(root / chain.name)
                atomic_write_json(store.ind(chain.stage_id(k)) / "stage.json", dataclasses.asdict(chain.stages[k]))
                store.write_result(chain.stage_id(k), result)
                if on_stage is not None:
                    on_stage(chain, k, result)

            executor.run([j for j, _, _ in jobs], record)
    finally:
        if owns:
            executor.close()
    return [chain_result(root, c) for c in chains]


def write_summary(root: Path, results: Sequence[ChainResult], group_key: str, info: dict[str, Any]) -> dict[str, Any]:
    """``root/summary.json``: every chain ever run in this study folder, and per group (a mode, a budget)
    the final scores with their IQM / mean / median and 95 % intervals.

    Chains from earlier invocations (other modes, seeds or subsequences) are kept, so a study can be
    grown one command at a time.
    """
    from forge.experiment import stats
    from forge.io import read_json

    path = root / "summary.json"
    chains = dict(read_json(path).get("chains", {})) if path.is_file() else {}
    chains.update({r.chain.name: r.to_dict() for r in results})
    groups: dict[str, list[float]] = {}
    for c in chains.values():
        if c.get("final_fitness") is not None:
            groups.setdefault(str(c["group"]), []).append(float(c["final_fitness"]))
    estimates = stats.aggregate_estimates(groups, reps=2000) if groups else {}
    summary = {**info, "group_key": group_key, "chains": chains,
               "groups": {k: {"scores": v, **{agg: e.to_dict() for agg, e in estimates[k].items()}}
                          for k, v in sorted(groups.items())}}
    atomic_write_json(path, summary)
    return summary
