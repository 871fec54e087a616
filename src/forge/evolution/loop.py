"""The generation loop (Algorithm 1 with REvolve's rules), resumable at any point.

One generation:

1. **Plan** every child from the database as it stood at the generation's start: operator
   (crossover with ``crossover_prob`` else mutation; ``initial`` in generation 0 or while the
   database is empty), island, reward parents, policy parent, seeds. All draws come from
   ``SeedSequence(seed, spawn_key=(generation, child))``, so a resumed run plans identically and
   the K children are independent (they can train in parallel). Planning and selection are pure
   functions in :mod:`forge.evolution.planning`; the parts a run is built from, in
   :mod:`forge.evolution.assembly`.
2. **Propose**: ask the designer for each child's reward; each answer is stored at once.
3. **Train** the children through the executor; each result is stored as it arrives.
4. **Select**: offer the children to their islands in child order (so completion order never
   matters), then migrate with probability ``migration_prob``; write ``state.json``.

A failed child (designer error, rejected reward, exception, NaN, crash, time-out) gets fitness 0
and an error record and is never admitted to the database: its reward is broken and it may have no
checkpoint, so it must not become anyone's parent. If a whole generation fails the database is
unchanged and the run goes on; if the database is empty (generation 0 failed entirely) the next
generation asks the designer for fresh initial rewards again.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from forge.adapt.candidate import CandidateResult
from forge.designers.base import DesignerUnavailable, ParentInfo, Proposal, RewardDesigner
from forge.errors import ConfigError, Interrupted
from forge.evolution import database as dbf
from forge.evolution import tensorboard_log
from forge.evolution.assembly import (
    build_designer,
    build_executor,
    comparable_config,
    pretraining_env_steps,
    resolved_config_dict,
    software_on_resume,
)
from forge.evolution.config import RunConfig
from forge.evolution.preflight import preflight
from forge.evolution.planning import INITIAL_KEY, ChildPlan, int_seed, n_islands, plan_generation, select
from forge.evolution.state import RunState
from forge.evolution.store import RunStore
from forge.execution.base import Executor, JobStream
from forge.execution.jobs import CandidateJob, task_file_payload
from forge.rewards.stats import format_component_stats
from forge.software import software
from forge.stopping import stopped_by
from forge.tasks.holding import describe_held_pose
from forge.tasks.spec import TaskSpec

log = logging.getLogger(__name__)


class RunInterrupted(Interrupted):
    """Ctrl-C or SIGTERM stopped the run; everything finished so far is on disk."""


# --- observers ---------------------------------------------------------------------------------
class LoopObserver:
    """Hooks for a live view; every method is optional and runs in the driver."""

    def run_start(self, config: RunConfig, run_dir: Path, generation: int) -> None: ...
    def generation_start(self, generation: int, total: int, todo: int) -> None: ...
    def candidate_event(self, kind: str, ident: str, steps: int) -> None: ...
    def candidate_done(self, ident: str, result: CandidateResult) -> None: ...
    def generation_end(self, summary: Mapping[str, Any]) -> None: ...
    def run_end(self, outcome: "RunOutcome") -> None: ...


@dataclass
class RunOutcome:
    run_dir: Path
    generations_done: int
    best_id: str | None
    best_fitness: float | None
    winning_lineage: list[str]
    costs: dict[str, Any]
    database: dbf.Database
    history: list[dict[str, Any]] = field(default_factory=list)


# --- the loop ----------------------------------------------------------------------------------
class Evolution:
    """One run: call :meth:`run`. Resumes transparently when ``run_dir`` already holds a state."""

    def __init__(
        self,
        config: RunConfig,
        run_dir: str | Path,
        *,
        designer: RewardDesigner | None = None,
        executor: Executor | None = None,
        observer: LoopObserver | None = None,
        trainer: Any = None,
    ) -> None:
        self.config = config
        self.store = RunStore(run_dir)
        self.method = config.method
        self.evo = config.evolution
        self.observer = observer or LoopObserver()
        self._designer = designer
        self._executor = executor
        self._owns_executor = executor is None
        self._trainer = trainer
        self._task: TaskSpec | None = None
        self._task_files: tuple[tuple[str, str], ...] | None = None  # --task-file texts, read once

    # lazily built parts
    @property
    def designer(self) -> RewardDesigner:
        if self._designer is None:
            self._designer = build_designer(self.config, self.store)
        return self._designer

    @property
    def executor(self) -> Executor:
        if self._executor is None:
            self._executor = build_executor(self.config, self._trainer)
        return self._executor

    @property
    def task(self) -> TaskSpec:
        if self._task is None:
            from forge.tasks import get_task, load_task_file

            for f in self.config.task_files:
                load_task_file(f)
            self._task = get_task(self.config.task, **dict(self.config.task_options))
        return self._task

    def _check(self) -> None:
        """Everything that can fail before training fails here, before anything is written: an unknown
        task, a designer without an endpoint, and what :func:`~forge.evolution.preflight.preflight` checks."""
        preflight(self.config, self.task)
        _ = self.designer

    # state
    def _save_state(self, state: RunState) -> None:
        state.wall_time_s = self._wall_before + (time.monotonic() - self._t0)
        state.costs = self.store.costs(state.wall_time_s, self._pretrain_steps)
        best = self.store.best()
        state.best = None if best is None else {"id": best[0], "fitness": best[1]}
        self.store.write_state(state)

    def run(self) -> RunOutcome:
        if self.store.root.exists() and not self.store.root.is_dir():
            raise ConfigError(f"{self.store.root} is a file, not a run directory; pass another --out")
        self._check()
        self._t0 = time.monotonic()
        self._pretrain_steps = pretraining_env_steps(self.config.prior if self.method.uses_prior else None)
        if self.store.exists():
            state = self.store.read_state()
            stored = self.store.read_config()
            if comparable_config(stored) != comparable_config(self.config.to_dict()):
                raise ConfigError(
                    f"{self.store.root} holds a run with a different configuration; continue it with "
                    f"`forge resume {self.store.root}` or write this one to another directory"
                )
            changes, updated = software_on_resume(stored, software(), state.generation)
            if updated is not None:
                self.store.write_config(updated)
                log.warning("%s was last run under other software (%s): what it finished is kept, the children "
                            "trained from generation %d on are this software's, and config.json records it",
                            self.store.root, "; ".join(changes), state.generation)
        else:
            self.store.write_config(resolved_config_dict(self.config))
            state = RunState.initial(n_islands(self.evo, self.method), self.evo.seed)
        self._wall_before = state.wall_time_s
        # a kill between writing generations.json and state.json leaves one summary too many
        history = [h for h in self.store.read_generations() if int(h["generation"]) < state.generation]
        self.observer.run_start(self.config, self.store.root, state.generation)
        try:
            state.status = "running"
            while state.generation < self.evo.generations:
                summary = self._generation(state)
                history.append(summary)
                self.store.write_generations(history)
                self.store.write_winning_lineage()
                self._save_state(state)
                tensorboard_log.write_generation(self.store.root, summary, state.costs["candidate_env_steps"])
                self.observer.generation_end(summary)
            state.status = "finished"
            self._save_state(state)
        except KeyboardInterrupt as stop:
            state.status = "interrupted"
            self._save_state(state)
            raise RunInterrupted(
                f"stopped by {stopped_by(stop)}; finished individuals are kept, continue with: forge resume {self.store.root}"
            ) from None
        except DesignerUnavailable as exc:
            state.status = "stopped"
            self._save_state(state)
            raise DesignerUnavailable(
                f"{exc}. The run stopped; every finished individual and every answered proposal is kept, and the "
                f"children still without a reward are asked for again with: forge resume {self.store.root}"
            ) from None
        finally:
            if self._owns_executor and self._executor is not None:
                self._executor.close()
        outcome = self.outcome(state, history)
        self.observer.run_end(outcome)
        return outcome

    def outcome(self, state: RunState, history: list[dict[str, Any]]) -> RunOutcome:
        best = self.store.best()
        win = self.store.read_winning_lineage() or {}
        return RunOutcome(
            run_dir=self.store.root, generations_done=state.generation,
            best_id=best[0] if best else None, best_fitness=best[1] if best else None,
            winning_lineage=list(win.get("lineage", [])), costs=dict(state.costs),
            database=state.database, history=history,
        )

    def _generation(self, state: RunState) -> dict[str, Any]:
        """Plan (once), propose, train and select one generation; returns its summary.

        Proposing and training overlap: the designer works in a thread and each child's job joins the
        executor's stream the moment its reward is stored, so a candidate trains while the others'
        rewards are still being written (an LLM's reply takes seconds to minutes).
        """
        g, db = state.generation, state.database
        plans = self._plans(state, db, g)
        t_gen = time.monotonic()
        todo = [p for p in plans if not self.store.has_result(p.id)]
        self.observer.generation_start(g, len(plans), len(todo))
        if todo:
            self._train(state, todo, db, plans)
        results = {p.id: self.store.read_result(p.id) for p in plans}
        new_db, rows, migration = select(db, plans, results, self.evo, self.method)
        summary = self._summary(g, rows, new_db, migration, time.monotonic() - t_gen)
        state.generation, state.database, state.plans = g + 1, new_db, None
        return summary

    def _train(self, state: RunState, todo: Sequence[ChildPlan], db: dbf.Database,
               plans: Sequence[ChildPlan]) -> None:
        """Propose the children that lack a reward (in a thread) while the executor trains each child
        whose reward is stored; children the designer gave nothing usable are recorded as failed."""
        inits = self._parent_checkpoints(todo)
        stream = JobStream()
        unusable: list[tuple[str, str]] = []

        def stored(plan: ChildPlan) -> None:
            job = self._job(plan, inits)
            if isinstance(job, str):
                unusable.append((plan.id, job))
            else:
                stream.put(job)

        self._task_file_payload()  # read once here, not raced for by the proposer thread
        missing = []
        for plan in todo:
            if self.store.has_proposal(plan.id):
                stored(plan)
            else:
                missing.append(plan)
        proposer = _Proposer(lambda stop: self._propose(missing, db, plans, stored, stop), stream)
        try:
            self.executor.run(stream, lambda job, result: self._record(state, job.id, result), self.observer.candidate_event)
        finally:
            proposer.stop()
        for ident, error in unusable:
            self._record(state, ident, CandidateResult.failure(f"the designer gave no usable reward: {error}"))
        proposer.raise_error()

    def _plans(self, state: RunState, db: dbf.Database, g: int) -> list[ChildPlan]:
        """This generation's plans: drawn and saved on first entry, read back on a resume."""
        if state.plans is None:
            state.plans = plan_generation(db, g, self.evo, self.method)
            self._save_state(state)
        return list(state.plans)

    def _parent_checkpoints(self, todo: Sequence[ChildPlan]) -> dict[str, bytes | None]:
        """The parents' checkpoints, each read once (many children share a parent)."""
        return {pid: self.store.checkpoint_bytes(pid) for pid in sorted({p.init_from for p in todo if p.init_from})}

    def _job(self, plan: ChildPlan, inits: Mapping[str, bytes | None]) -> CandidateJob | str:
        """The child's training job, or why its stored proposal cannot be trained."""
        prop = self.store.read_proposal(plan.id)
        if prop.get("error") or not prop["source"].strip():
            return str(prop.get("error") or "empty source")
        return CandidateJob(
            id=plan.id, task=self.config.task, reward_source=prop["source"], budget=self.evo.budget,
            learner=self.method.learner, seed=plan.train_seed, **self.config.job_settings(),
            init=inits[plan.init_from] if plan.init_from else None,
            uses_prior=self.method.uses_prior, task_options=dict(self.config.task_options),
            task_files=self._task_file_payload(),
        )

    def _task_file_payload(self) -> tuple[tuple[str, str], ...]:
        if self._task_files is None:
            self._task_files = task_file_payload(self.config.task_files)
        return self._task_files

    def _summary(self, g: int, rows: list[dict[str, Any]], db: dbf.Database, migration: dbf.Migration | None,
                 wall_time_s: float) -> dict[str, Any]:
        """The generation's record in generations.json (and the live view's last line)."""
        ok = [r["fitness"] for r in rows if r["error"] is None]
        best = self.store.best()
        return {
            "generation": g,
            "children": rows,
            "best": max(ok) if ok else None,
            "mean": float(np.mean(ok)) if ok else None,
            "failed": sum(r["error"] is not None for r in rows),
            "accepted": sum(r["accepted"] for r in rows),
            "best_so_far": best[1] if best else None,
            "best_so_far_id": best[0] if best else None,
            "migration": migration.to_dict() if migration else None,
            "database": db.to_dict(),
            "wall_time_s": round(wall_time_s, 3),
        }

    def _record(self, state: RunState, ident: str, result: CandidateResult) -> None:
        if result.error is None and not math.isfinite(result.fitness):
            result = dataclasses.replace(result, fitness=0.0, checkpoint=None, error=f"non-finite fitness {result.fitness}")
        if result.error is not None:
            result = dataclasses.replace(result, fitness=0.0)
        self.store.write_result(ident, result)
        tensorboard_log.write_candidate(self.store.root, ident, result.metrics,
                                    None if result.error else result.fitness, result.env_steps)
        self._save_state(state)
        self.observer.candidate_done(ident, result)

    def _parent(self, ident: str, fitness: float) -> ParentInfo:
        stats = self.store.component_stats(ident)
        return ParentInfo(
            id=ident,
            source=self.store.reward_source(ident),
            fitness=float(fitness) if self.method.show_fitness else None,
            component_stats=format_component_stats(stats) if stats else "",
            behaviour=describe_held_pose(self.store.read_result(ident).get("evaluation", {}).get("held_pose", [])),
        )

    def _propose(self, plans: Sequence[ChildPlan], db: dbf.Database, generation_plans: Sequence[ChildPlan],
                 stored: Callable[[ChildPlan], None], stop: threading.Event) -> None:
        """Ask the designer for every plan lacking a stored answer, store each answer the moment it
        comes and call ``stored(plan)`` after it (the loop then queues that child's training).

        Initial rewards come from one ``initial`` call for all of the generation's initial children,
        even when only some are missing after a kill: the same (n, seed) reproduces the same list (the
        LLM's from its cache), so each missing child gets exactly the reward it would have had. The
        other children are asked :meth:`RunConfig.proposals_in_flight` at a time. Once ``stop`` is set
        no new request is sent; answers already on their way are still stored (a resume reuses them).
        """
        if not plans:
            return
        fitness = {m.id: m.fitness for m in db.members()}
        missing = {p.id for p in plans}

        def keep(plan: ChildPlan, prop: Proposal) -> None:
            self.store.write_proposal(plan.id, prop, plan.to_dict())
            stored(plan)

        initial = [p for p in generation_plans if p.operator == "initial"]
        if any(p.id in missing for p in initial):
            g = initial[0].generation
            proposals = list(self.designer.initial(self.task, len(initial), seed=int_seed(self.evo.seed, g, INITIAL_KEY)))
            for i, plan in enumerate(initial):
                if plan.id in missing:
                    keep(plan, proposals[i] if i < len(proposals) else _missing(plan))
        others = [p for p in plans if p.operator != "initial"]

        def ask(plan: ChildPlan) -> Proposal:
            parents = [self._parent(pid, fitness[pid]) for pid in plan.reward_parents]
            if plan.operator == "crossover":
                got = self.designer.crossover(self.task, parents, 1, seed=plan.designer_seed)
            else:
                got = self.designer.mutate(self.task, parents[0], 1, seed=plan.designer_seed)
            got = list(got)
            return got[0] if got else _missing(plan)

        workers = self.config.proposals_in_flight()
        if workers == 1 or len(others) <= 1:
            for plan in others:
                if stop.is_set():
                    return
                keep(plan, ask(plan))
            return
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="forge-propose")
        first_error: BaseException | None = None
        try:
            futures = {pool.submit(ask, plan): plan for plan in others}
            for fut in as_completed(futures):
                try:
                    prop = fut.result()
                except Exception as exc:  # noqa: BLE001 - the answers still arriving are kept first
                    first_error = first_error or exc
                    continue
                keep(futures[fut], prop)
                if stop.is_set():
                    return
        finally:
            pool.shutdown(wait=not stop.is_set(), cancel_futures=True)
        if first_error is not None:
            raise first_error


class _Proposer:
    """The designer's side of a generation, in a thread: ``work(stop)`` proposes and queues jobs;
    when it ends, for any reason, the job stream is finished so the executor stops waiting for more.
    An error it raised is raised again in the driver by :meth:`raise_error`, after the children
    already queued have trained (their rewards were good; only the designer failed)."""

    def __init__(self, work: Callable[[threading.Event], None], stream: JobStream) -> None:
        self._stop = threading.Event()
        self._error: BaseException | None = None

        def main() -> None:
            try:
                work(self._stop)
            except BaseException as exc:  # noqa: BLE001 - handed to the driver thread
                self._error = exc
            finally:
                stream.finish()

        # a daemon: Ctrl-C must not wait for a reply the run no longer needs
        self._thread = threading.Thread(target=main, name="forge-proposer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Send no new request; wait for the thread only if it has already finished its work."""
        self._stop.set()
        self._thread.join(timeout=0.1)

    def raise_error(self) -> None:
        self._thread.join()
        if self._error is not None:
            raise self._error


def _missing(plan: ChildPlan) -> Proposal:
    """The record of a child the designer returned nothing for (it fails, and the run goes on)."""
    return Proposal("", "", plan.operator, error="the designer returned no proposal for this child")


def run_evolution(
    config: RunConfig,
    run_dir: str | Path,
    *,
    designer: RewardDesigner | None = None,
    executor: Executor | None = None,
    observer: LoopObserver | None = None,
    trainer: Any = None,
) -> RunOutcome:
    """Run (or continue) an evolution in ``run_dir``; see :class:`Evolution`."""
    return Evolution(config, run_dir, designer=designer, executor=executor, observer=observer, trainer=trainer).run()
