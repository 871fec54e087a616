"""Choosing a body's fine-tuning settings: a few candidate settings x seeds, fine-tuned from the prior.

Measured on the bodies of benchmarks/RESULTS.md, no one fine-tuning setting serves them all: the
``cpu`` preset (the actor at every critic step) gets the cheetah out of pi0's standing pose, a slower
actor (``lr=3e-4``, TD3's delay, batch 256) does best on Walker2d, and on Ant, whose pi0 already
walks and whose reward pays for pushing less, only keeping z* and anchoring the actor to pi0 keeps
the walk. So a body's settings are chosen once, like its prior: :func:`run_calibration` fine-tunes
pi0/psi0 under one reward (the body's standard one) with each candidate for every seed, each cell a
job on an executor (serial, or Ray across a cluster) exactly like an evolution's child, scored with
the task's deterministic evaluation; :func:`choose` takes the best mean unless the seeds' noise
leaves it level with others, then the steadiest of those, and ``forge calibrate --write`` stores the
choice in the prior (:mod:`forge.adapt.body_settings`).

A calibration is a study directory: ``spec.json`` (what it measures) and ``cells.jsonl`` (one line
per finished cell, fsynced, each with the settings it ran with), so a killed calibration resumes cell
by cell, and a second one in the same folder with other options, or a resume under code that would run
a finished cell with other settings, is refused. Its env steps (candidates x seeds x budget) are a cost of the
body, paid once, like pretraining's; they are recorded with the choice.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import statistics
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from forge.adapt.config import FALL_PROBING, settings_changed
from forge.errors import ConfigError
from forge.io import atomic_write_json, read_json
from forge.numbers import decimals_for
from forge.software import rows_made_otherwise, software

log = logging.getLogger(__name__)

SPEC_FILE = "spec.json"
CELLS_FILE = "cells.jsonl"
ZERO_SHOT = "zero-shot"
"""The row of pi(., z*) before fine-tuning (the preset's skill fit), never a candidate to choose."""


@dataclass(frozen=True)
class Candidate:
    """One setting to try: a name and overrides of the preset (none: the preset itself)."""

    name: str
    settings: tuple[tuple[str, Any], ...] = ()

    def overrides(self) -> dict[str, Any]:
        return dict(self.settings)

    def describe(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.settings) or "the preset as it is"


_PROBING = tuple((k, v) for k, v in FALL_PROBING.items() if k != "keep_best_probe_same_starts")
"""Short deterministic probes of a copy every 1000 env steps (docs/adapt.md, "Scoring copies by their own
deterministic probes"), shared by the two probing candidates."""

DEFAULT_CANDIDATES: tuple[Candidate, ...] = (
    Candidate("preset"),
    # what did best on Walker2d's priors (RESULTS, "The fine-tuning settings on the alive-bonus priors")
    Candidate("slower-actor", (("lr", 3e-4), ("actor_delay", 2), ("batch_size", 256))),
    # what kept Ant's zero-shot walk on two priors (RESULTS, "Ant-v5 again")
    Candidate("keep-start", (("refit_every", 1_000_000), ("actor_anchor", 4.0))),
    # what met the 10K target on both Walker2d priors and on one Ant prior (RESULTS, "Probing copies deterministically")
    Candidate("probe-best", _PROBING),
    # the same, every copy probed from the same start: met it on both Walker2d priors and both Ant priors
    # (RESULTS, "Probes from the same starts"); what the cpu preset adds on bodies that fall
    Candidate("probe-same", tuple(FALL_PROBING.items())),
)
"""The settings that did best on some body of the measured suite; ``--candidate`` adds or replaces."""


def parse_candidate(text: str) -> Candidate:
    """``NAME`` (one of :data:`DEFAULT_CANDIDATES`) or ``NAME:key=value,key=value`` (overrides of the preset)."""
    from forge.fields import parse_assignment

    name, _, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise ConfigError(f"a candidate needs a name: NAME or NAME:key=value,..., got {text!r}")
    if not rest.strip():
        known = {c.name: c for c in DEFAULT_CANDIDATES}
        if name not in known:
            raise ConfigError(f"unknown candidate {name!r}: name one of {', '.join(known)} or give its settings "
                              f"as {name}:key=value,key=value")
        return known[name]
    items = [parse_assignment(item) for item in rest.split(",") if item.strip()]
    return Candidate(name, tuple(items))


@dataclass(frozen=True)
class CalibrationSpec:
    """What one calibration measures; stored as ``spec.json`` so a resume measures the same."""

    task: str
    reward_sha256: str
    candidates: tuple[Candidate, ...]
    seeds: tuple[int, ...]
    budget: int
    preset: str = "cpu"
    eval_episodes: int | None = None
    task_options: Mapping[str, Any] = field(default_factory=dict)
    zero_shot: bool = True
    """Also score pi(., z*) before any fine-tuning, per seed (evaluation only, no env steps of training):
    what the start alone gives, and so what the fine-tuning of each candidate adds to it or loses."""

    def __post_init__(self) -> None:
        from forge.adapt.body_settings import validate_settings

        if not self.candidates:
            raise ConfigError("a calibration needs at least one candidate setting")
        names = [c.name for c in self.candidates]
        if ZERO_SHOT in names:
            raise ConfigError(f"{ZERO_SHOT!r} names the start's own row; call the candidate something else")
        if len(set(names)) != len(names):
            raise ConfigError(f"candidate names must differ, got {names}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"a calibration needs one or more different seeds, got {list(self.seeds)}")
        if self.budget < 1:
            raise ConfigError(f"the budget is env steps per cell and must be at least 1, got {self.budget}")
        if self.eval_episodes is not None and self.eval_episodes < 1:
            raise ConfigError(f"eval_episodes must be at least 1, got {self.eval_episodes}")
        for c in self.candidates:
            if "initial_policy" in c.overrides():
                raise ConfigError(f"candidate {c.name!r}: a calibration fine-tunes pi0/psi0; leave initial_policy out")
            validate_settings(self.preset, c.overrides(), f"candidate {c.name!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["candidates"] = [{"name": c.name, "settings": dict(c.settings)} for c in self.candidates]
        d["seeds"], d["task_options"] = list(self.seeds), dict(self.task_options)
        return json.loads(json.dumps(d))  # the stored form, so a resumed spec compares equal

    @property
    def env_steps(self) -> int:
        """Env steps the whole calibration costs (evaluation episodes not counted, as everywhere)."""
        return len(self.candidates) * len(self.seeds) * self.budget


def reward_digest(source: str) -> str:
    return hashlib.sha256(source.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CandidateSummary:
    """One candidate's cells: fitness per seed, its mean, spread and worst seed."""

    candidate: Candidate
    fitness: tuple[float, ...]
    failed: int = 0

    @property
    def mean(self) -> float:
        return statistics.fmean(self.fitness) if self.fitness else -math.inf

    @property
    def std(self) -> float:
        return statistics.stdev(self.fitness) if len(self.fitness) > 1 else 0.0

    @property
    def worst(self) -> float:
        return min(self.fitness) if self.fitness else -math.inf

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.candidate.name, "settings": dict(self.candidate.settings), "fitness": list(self.fitness),
                "mean": self.mean if self.fitness else None, "std": self.std, "failed": self.failed}


def table_rows(summaries: Sequence[CandidateSummary], zero_shot: CandidateSummary | None,
               chosen: str) -> list[tuple[str, str, str, str, str]]:
    """The rows ``forge calibrate`` prints (candidate, settings, per seed, mean ± std, worst), the start's
    own row first. Per-seed fitness gets the decimals that show the largest mean to two significant
    digits, the rest at least three: a humanoid's seeds read 0.041 / 0.028, not 0.04 / 0.03."""
    shown = ([zero_shot] if zero_shot is not None else []) + list(summaries)
    seed_decimals = decimals_for(s.mean for s in shown if s.fitness)
    decimals = max(3, seed_decimals)
    rows = []
    for s in shown:
        is_start = s is zero_shot
        name = f"({ZERO_SHOT})" if is_start else s.candidate.name + (" ✓" if s.candidate.name == chosen else "")
        what = "π(·, z*) before fine-tuning" if is_start else s.candidate.describe()
        seeds = " / ".join(f"{f:.{seed_decimals}f}" for f in s.fitness) + (f" ({s.failed} failed)" if s.failed else "")
        rows.append((name, what, seeds, f"{s.mean:.{decimals}f} ± {s.std:.{decimals}f}", f"{s.worst:.{decimals}f}"))
    return rows


def summarise(spec: CalibrationSpec, rows: Sequence[Mapping[str, Any]]) -> list[CandidateSummary]:
    """Per candidate, in the spec's order, the fitness of its finished cells (seed order)."""
    return [summary_of(c, rows) for c in spec.candidates]


def summary_of(candidate: Candidate, rows: Sequence[Mapping[str, Any]]) -> CandidateSummary:
    """One row name's finished cells, in seed order."""
    mine = sorted((r for r in rows if r["candidate"] == candidate.name), key=lambda r: r["seed"])
    return CandidateSummary(candidate, tuple(float(r["fitness"]) for r in mine if r.get("error") is None),
                            sum(r.get("error") is not None for r in mine))


RULES = ("steady", "mean", "worst")
"""How :func:`choose` ranks candidates; ``steady`` by default (docs/adapt.md, "How the choice is made")."""


def check_rule(rule: str) -> str:
    """``rule`` when :func:`choose` knows it; otherwise a ConfigError naming the rules (``forge calibrate``
    asks before it trains a cell)."""
    if rule not in RULES:
        raise ConfigError(f"unknown calibration rule {rule!r}; choose one of {', '.join(RULES)}")
    return rule


def _eligible(summaries: Sequence[CandidateSummary]) -> list[CandidateSummary]:
    eligible = [s for s in summaries if s.fitness and not s.failed]
    if not eligible:
        raise ConfigError("no candidate finished all of its cells without failing; nothing to choose")
    return eligible


def best_mean(summaries: Sequence[CandidateSummary]) -> CandidateSummary:
    """The eligible candidate with the best mean fitness over its seeds (``max`` keeps the first of equals,
    so a tie goes to the earlier candidate: the preset comes first by default)."""
    return max(_eligible(summaries), key=lambda s: s.mean)


def level_with(summaries: Sequence[CandidateSummary], leader: CandidateSummary) -> list[CandidateSummary]:
    """The eligible candidates the leader is not clearly ahead of (within two standard errors of the
    difference of the means, :class:`Separation`), the leader among them, in the given order."""
    return [s for s in _eligible(summaries)
            if s.candidate.name == leader.candidate.name or not _apart(leader, s).clear]


def choose(summaries: Sequence[CandidateSummary], rule: str = "steady") -> CandidateSummary:
    """The candidate a calibration stores; a candidate with a failed cell cannot be chosen.

    - ``mean``: the best mean fitness over the seeds.
    - ``worst``: the best worst seed.
    - ``steady`` (the default): the best mean when its lead is clear; when it is not, of the candidates
      level with it within the seeds' noise, the one whose worst seed is best. Three seeds rarely tell two
      settings apart, and then a setting whose seeds all do about as well is worth more than one whose mean
      rests on one lucky seed: a run's children are each fine-tuned once, on one seed, so a setting that
      sometimes holds still makes the search rank rewards by luck (benchmarks/RESULTS.md, "How the
      calibration chooses").

    Ties go to the higher mean, then to the earlier candidate."""
    if check_rule(rule) == "mean":
        return best_mean(summaries)
    pool = _eligible(summaries) if rule == "worst" else level_with(summaries, best_mean(summaries))
    return max(pool, key=lambda s: (s.worst, s.mean))


@dataclass(frozen=True)
class Separation:
    """How far the chosen candidate is ahead of the next best, against the seeds' noise."""

    runner_up: str
    lead: float
    standard_error: float

    @property
    def clear(self) -> bool:
        """The lead exceeds two standard errors of the difference of the two means (about 95 %)."""
        return self.lead > 2.0 * self.standard_error

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "clear": self.clear}


def _apart(best: CandidateSummary, other: CandidateSummary) -> Separation:
    se = math.sqrt(best.std ** 2 / len(best.fitness) + other.std ** 2 / len(other.fitness))
    return Separation(other.candidate.name, best.mean - other.mean, se)


def separation(summaries: Sequence[CandidateSummary], best: CandidateSummary) -> Separation | None:
    """``best``'s lead in mean over the next best eligible candidate (negative when that one's mean is
    higher); None when there is no other."""
    others = [s for s in summaries if s.candidate.name != best.candidate.name and s.fitness and not s.failed]
    if not others:
        return None
    return _apart(best, max(others, key=lambda s: s.mean))


def explain(summaries: Sequence[CandidateSummary], chosen: CandidateSummary, rule: str) -> str | None:
    """One sentence on a choice the numbers leave open, or None when the chosen mean leads clearly."""
    leader = best_mean(summaries)
    if chosen.candidate.name != leader.candidate.name:
        gap = leader.mean - chosen.mean
        if rule == "worst":
            return (f"chosen by its worst seed ({chosen.worst:.3g}); {leader.candidate.name} has the best mean, "
                    f"{gap:.3g} ahead")
        noise = 2 * _apart(leader, chosen).standard_error
        return (f"{leader.candidate.name} has the best mean, but its lead over {chosen.candidate.name} ({gap:.3g}) "
                f"is within two standard errors of the seeds' noise ({noise:.3g}), and of the candidates level "
                f"with it {chosen.candidate.name}'s worst seed ({chosen.worst:.3g}) is the best")
    apart = separation(summaries, chosen)
    if apart is None or apart.clear:
        return None
    return (f"its lead over {apart.runner_up} ({apart.lead:.3g}) is within two standard errors of the seeds' "
            f"noise ({2 * apart.standard_error:.3g}): more seeds (--seed) would tell them apart")


@dataclass
class Calibration:
    """A finished (or partly finished) calibration and its choice."""

    spec: CalibrationSpec
    rows: list[dict[str, Any]]

    @property
    def summaries(self) -> list[CandidateSummary]:
        return summarise(self.spec, self.rows)

    @property
    def zero_shot(self) -> CandidateSummary | None:
        """The start's own fitness per seed, when the spec measures it."""
        if not self.spec.zero_shot:
            return None
        return summary_of(Candidate(ZERO_SHOT), self.rows)

    @property
    def complete(self) -> bool:
        done = {(r["candidate"], r["seed"]) for r in self.rows}
        return all((name, s) in done for name in cell_names(self.spec) for s in self.spec.seeds)

    def chosen(self, rule: str = "steady") -> CandidateSummary:
        if not self.complete:
            raise ConfigError("the calibration has unfinished cells; run it to the end before choosing")
        return choose(self.summaries, rule)

    def record(self, command: str = "", rule: str = "steady") -> dict[str, Any]:
        """What the prior's settings file keeps about how its settings were chosen."""
        best = self.chosen(rule)
        zero, summaries = self.zero_shot, self.summaries
        apart = separation(summaries, best)
        return {"task": self.spec.task, "reward_sha256": self.spec.reward_sha256, "budget": self.spec.budget,
                "seeds": list(self.spec.seeds), "eval_episodes": self.spec.eval_episodes,
                "env_steps": self.spec.env_steps, "rule": rule, "chosen": best.candidate.name,
                "separation": None if apart is None else apart.to_dict(),
                "candidates": [s.to_dict() for s in summaries],
                "zero_shot": None if zero is None else zero.to_dict(), "command": command}


def cell_names(spec: CalibrationSpec) -> list[str]:
    """The row names a calibration trains: the zero-shot reference (when measured), then every candidate."""
    return ([ZERO_SHOT] if spec.zero_shot else []) + [c.name for c in spec.candidates]


def read_cells(path: Path) -> list[dict[str, Any]]:
    """Every complete line of a cells file (a line cut short by a kill is dropped and its cell redone)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and {"candidate", "seed", "fitness"} <= set(row):
            rows.append(row)
    return rows


def _append_line(path: Path, row: Mapping[str, Any]) -> None:
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")
        f.flush()
        os.fsync(f.fileno())


def open_study(out_dir: str | Path, spec: CalibrationSpec) -> list[dict[str, Any]]:
    """Create the study folder, or check that the one there measures ``spec``; its finished cells."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stored, wanted_spec = out_dir / SPEC_FILE, spec.to_dict()
    if stored.is_file():
        before = read_json(stored)
        if before != wanted_spec:
            changed = sorted(k for k in set(before) | set(wanted_spec) if before.get(k) != wanted_spec.get(k))
            raise ConfigError(f"{out_dir} holds a calibration of other settings (differs in {', '.join(changed)}); "
                              "pass the same options to resume it, or another --out")
    else:
        atomic_write_json(stored, wanted_spec)
    wanted = {(name, s) for name in cell_names(spec) for s in spec.seeds}
    return [r for r in read_cells(out_dir / CELLS_FILE) if (r["candidate"], r["seed"]) in wanted]


def refuse_changed_cells(out_dir: str | Path, rows: Sequence[Mapping[str, Any]], now: Mapping[str, dict[str, Any]]) -> None:
    """Stop a resume whose code would run a finished cell with other settings than it recorded (``now``:
    each row name's settings as resolved for the task today): a candidate is kept by name and overrides,
    so a change of the preset or of its rule for bodies that fall would otherwise rank cells made under
    two settings as one candidate. Rows from before settings were recorded are taken as they are."""
    changed = [f"{r['candidate']} seed {r['seed']}: " + ", ".join(differ) for r in rows
               if r.get("settings") is not None and r["candidate"] in now
               and (differ := settings_changed(r["settings"], now[r["candidate"]]))]
    if changed:
        raise ConfigError(f"{out_dir} holds {len(changed)} finished cell(s) that this code would run with other "
                          "settings than they were made with:\n  " + "\n  ".join(changed)
                          + "\npass another --out, or remove those lines from cells.jsonl to make them again")


def run_calibration(
    prior_dir: str | Path,
    spec: CalibrationSpec,
    reward_source: str,
    out_dir: str | Path,
    *,
    executor: Any = None,
    executor_config: Any = None,
    task_files: Sequence[str | Path] = (),
    on_cell: Callable[[dict[str, Any]], None] | None = None,
    on_event: Callable[[str, str, int], None] | None = None,
) -> Calibration:
    """Fine-tune pi0/psi0 for every candidate x seed not yet finished in ``out_dir``.

    Each cell is a :class:`~forge.execution.CandidateJob` of the FORGE learner with the candidate's
    settings over ``spec.preset``: the training and deterministic evaluation (the task's episodes, the
    same evaluation seeds for every cell) that an evolution's child gets, so the choice ranks what a
    run would see. The cells go to ``executor`` (default: one built from ``executor_config``, an
    :class:`~forge.evolution.config.ExecutorConfig`; serial when None), which may run them in parallel;
    each finished one is appended to ``cells.jsonl`` by this driver alone."""
    from forge.adapt.candidate import SF_LEARNER
    from forge.adapt.config import AdaptConfig
    from forge.evolution.assembly import executor_from
    from forge.evolution.config import ExecutorConfig
    from forge.execution.jobs import CandidateJob, task_file_payload
    from forge.prior.artifact import open_prior
    from forge.rewards import RewardError, RewardProgram
    from forge.tasks import get_task

    if reward_digest(reward_source) != spec.reward_sha256:
        raise ConfigError("the reward source does not match the calibration's reward (its sha256 differs)")
    task = get_task(spec.task, **dict(spec.task_options))
    try:  # fail before anything trains, not once per cell
        RewardProgram.from_source(reward_source, task)
    except RewardError as exc:
        raise ConfigError(f"the calibration's reward is rejected for {task.name}: {exc}") from None
    open_prior(prior_dir, task.embodiment)  # the right body, and readable, before any worker loads it
    rows = open_study(out_dir, spec)
    rows_to_train = ([(Candidate(ZERO_SHOT), 0)] if spec.zero_shot else []) + [(c, spec.budget) for c in spec.candidates]

    configs = {c.name: AdaptConfig.from_preset(spec.preset, **c.overrides(), initial_policy="prior",
                                               eval_episodes=spec.eval_episodes) for c, _ in rows_to_train}
    resolved = {name: config.for_task(task).recorded() for name, config in configs.items()}  # as each cell runs
    refuse_changed_cells(out_dir, rows, resolved)
    made_with = software()
    stale, changes = rows_made_otherwise(rows, made_with)
    if stale:
        log.warning("%s holds %d finished cell(s) made under other software (%s); they are kept beside the new ones",
                    out_dir, stale, "; ".join(changes))
    done = {(r["candidate"], r["seed"]) for r in rows}
    files = task_file_payload(task_files)
    jobs, cells = [], {}
    for candidate, budget in rows_to_train:
        for seed in spec.seeds:
            if (candidate.name, seed) in done:
                continue
            config = configs[candidate.name]
            job = CandidateJob(id=f"{candidate.name}.seed{seed}", task=spec.task, reward_source=reward_source,
                               budget=budget, learner=SF_LEARNER, seed=seed, adapt_config=config,
                               task_options=dict(spec.task_options), task_files=files, adapt_preset=spec.preset)
            jobs.append(job)
            cells[job.id] = (candidate.name, seed)

    def record(job: Any, result: Any) -> None:
        name, seed = cells[job.id]
        row = {"candidate": name, "seed": seed, "fitness": float(result.fitness),
               "episode_fitness": list(result.evaluation.get("episode_fitness", [])),
               "skill_r2": (result.metrics.get("skill_fits") or [{}])[0].get("r2") if result.ok else None,
               "wall_time_s": result.wall_time_s, "env_steps": result.env_steps,
               "error": None if result.ok else result.error, "settings": resolved[name],
               # the worker's software (on a Ray cluster each cell's own), the driver's where none came back
               "software": result.metrics.get("worker_software") or made_with}
        if result.ok and "keep_best" in result.metrics:  # which networks the cell returned, and why
            row["keep_best"] = {k: v for k, v in result.metrics["keep_best"].items() if k != "scores"}
        _append_line(Path(out_dir) / CELLS_FILE, row)
        rows.append(row)
        if on_cell is not None:
            on_cell(row)

    if jobs:
        owns = executor is None
        if owns:
            executor = executor_from(executor_config or ExecutorConfig(), prior_dir=str(prior_dir), budget=spec.budget)
        try:
            executor.run(jobs, record, on_event)
        finally:
            if owns:
                executor.close()
    return Calibration(spec, rows)
