"""Learning curves of four starts on any task: the prior's pi0/psi0, fresh networks on the prior's
phi, SB3 SAC from scratch (the paper's baseline) and sb3-contrib's CrossQ from scratch (the strongest
cheap peer at one update per env step).

Each cell (reward x start x seed) trains once to the last checkpoint and is scored at every
checkpoint with the task's deterministic evaluation (its fitness, e.g. mean forward velocity in m/s,
or metres travelled for a task that counts the whole horizon). Evaluation time is not counted in
the wall-clock column; the FORGE starts' time includes relabeling and the skill fit. Results are
appended to a JSON-lines file one finished cell at a time, so an interrupted study resumes where it
stopped (finished cells are skipped, a half-done cell is redone). Each line records the fine-tuning
settings its cell ran with, as resolved for the task; a resume whose code would run a finished cell
with other settings (a preset or its rule for bodies that fall changed since) stops and names them,
instead of putting cells of both into one table.

Usage (what benchmarks/RESULTS.md records):

    python benchmarks/learning_curves.py --out curves.jsonl                       # cheetah, shipped prior, full grid
    python benchmarks/learning_curves.py --prior DIR --starts prior --checkpoints 5000 --out curves.jsonl
    python benchmarks/learning_curves.py --task-file examples/walker2d.py --task walker2d-distance \
        --reward-file examples/walker2d_reward.py --prior priors/walker2d --checkpoints 2500 5000 10000 \
        --threshold 1.0 --out walker.jsonl                                        # a task of your own
    python benchmarks/learning_curves.py --summary curves.jsonl                   # print the tables only

``--workers 2`` runs two cells at once, each on one torch thread (2-core machines: never more
workers than cores, see RESULTS.md on oversubscribed threads). ``--set key=value`` overrides an
AdaptConfig field of the ``cpu`` preset for the FORGE starts (recorded with the cell). ``--prior-settings``
starts them from the settings ``forge calibrate --write`` stored with the prior (a run with that prior
does so by itself; a study states it, so that its cells say what they measured), under any ``--set``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue as queue_module
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from forge.numbers import decimals_for

STARTS = ("prior", "fresh", "sac", "crossq")
SCRATCH = ("sac", "crossq")  # from-scratch learners: no prior, no FORGE settings
REWARDS = ("forward_velocity", "target_speed")
TASK = "cheetah-run"


@dataclass(frozen=True)
class Cell:
    reward: str
    start: str
    seed: int
    prior: str
    checkpoints: tuple[int, ...]
    eval_episodes: int
    overrides: tuple[tuple[str, Any], ...] = ()
    task: str = TASK
    reward_file: str = ""  # a reward program file; empty: the task's starter named ``reward``
    task_files: tuple[str, ...] = ()
    task_options: tuple[tuple[str, Any], ...] = ()  # e.g. (("fitness_horizon", "full"),)

    def key(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)  # tuples are written as JSON lists


@dataclass
class Mark:
    env_steps: int
    fitness: float
    mean_length: float
    train_wall_s: float
    held_pose: int | None = None  # evaluation episodes that held a pose (measured against the prior's buffer)
    kept_from: int | None = None  # keep_best_window: env steps of the earlier copy scored here (None: the current)
    current_fitness: float | None = None  # with kept_from: what the current networks, which it replaced, score
    episode_fitness: list[float] | None = None  # each evaluation episode's fitness (episode i starts from seed 10,000 + i)


@dataclass
class CellResult:
    cell: Cell
    marks: list[Mark] = field(default_factory=list)
    skill_r2: float | None = None
    skill_fit: dict[str, Any] | None = None  # FORGE starts: the skill fit, with its in-task R^2 where the task names its states
    start_used: str | None = None
    held_episodes: int | None = None  # FORGE starts: training episodes that held a pose (docs/adapt.md)
    episodes: int | None = None
    pose_probes: list[dict[str, Any]] | None = None  # FORGE starts with pose_probe_every set: each probe
    keep_best: dict[str, Any] | None = None  # FORGE starts with keep_best_window set: every copy's score
    settings: dict[str, Any] | None = None  # the AdaptConfig the cell ran with, as resolved for its task
    software: dict[str, Any] | None = None  # FORGE's and its libraries' versions, and its source commit

    def to_json(self) -> str:
        d = {"key": self.cell.key(), "cell": asdict(self.cell), "marks": [asdict(m) for m in self.marks],
             "skill_r2": self.skill_r2, "skill_fit": self.skill_fit, "start_used": self.start_used, "held_episodes": self.held_episodes,
             "episodes": self.episodes, "pose_probes": self.pose_probes, "keep_best": self.keep_best,
             "settings": self.settings, "software": self.software}
        return json.dumps(d)


def cell_config(cell: Cell) -> Any:
    """The AdaptConfig a cell's learner is given: the ``cpu`` preset with the cell's overrides for the
    FORGE starts, the plain preset for the from-scratch learners."""
    from forge.adapt import AdaptConfig

    if cell.start in SCRATCH:
        return AdaptConfig.from_preset("cpu")
    return AdaptConfig.from_preset("cpu", **dict(cell.overrides), initial_policy=cell.start)


def cell_settings(cell: Cell, task: Any) -> dict[str, Any]:
    """The settings a cell runs with, as its results line records them: for the FORGE starts resolved for
    ``task`` as the fine-tuner resolves them (on a task that can fall the preset adds its probing keeper,
    ``AdaptConfig.for_task``)."""
    config = cell_config(cell)
    return (config if cell.start in SCRATCH else config.for_task(task)).recorded()


def cell_task(cell: Cell) -> Any:
    from forge.tasks import get_task, load_task_file

    for path in cell.task_files:
        load_task_file(path)
    return get_task(cell.task, **dict(cell.task_options))


def changed_since(rows: list[dict[str, Any]], cells: list[Cell]) -> list[str]:
    """For each finished row of ``cells`` whose recorded settings differ from what this code would run the
    cell with, one line naming the cell and the settings that changed. A key holds the cell's own
    settings (its ``--set`` overrides), not what the code resolves them to, so a change of a preset or of
    its rule for a task would otherwise put cells made before and after it into one table. Settings a
    row does not record (added to AdaptConfig since) are not compared."""
    from forge.adapt.config import settings_changed

    by_key = {c.key(): c for c in cells}
    tasks: dict[tuple[Any, ...], Any] = {}
    out = []
    for row in rows:
        cell = by_key.get(row["key"])
        if cell is None or row.get("settings") is None:
            continue
        which = (cell.task, cell.task_files, cell.task_options)
        if which not in tasks:
            tasks[which] = cell_task(cell)
        differ = settings_changed(row["settings"], cell_settings(cell, tasks[which]))
        if differ:
            out.append(f"{cell.start} seed {cell.seed}: " + ", ".join(differ))
    return out


def parse_overrides(items: list[str]) -> tuple[tuple[str, Any], ...]:
    """``key=value`` items read as every ``forge`` command reads ``--set`` (:func:`forge.fields.parse_assignment`)."""
    from forge.errors import ConfigError
    from forge.fields import parse_assignment

    try:
        return tuple(parse_assignment(item) for item in items)
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None


def with_prior_settings(prior: str, overrides: tuple[tuple[str, Any], ...]) -> tuple[tuple[str, Any], ...]:
    """The prior's own fine-tuning settings (``PRIOR/finetune_settings.json``) with ``overrides`` on top.

    The stored settings come first in their file's order and a ``--set`` of the same key replaces its
    value, so the cell records one value per key: what it ran with."""
    from forge.adapt.body_settings import read_body_settings, settings_path
    from forge.errors import ConfigError

    try:
        body = read_body_settings(prior)
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None
    if body is None:
        raise SystemExit(f"--prior-settings: {settings_path(prior)} does not exist; "
                         "store a body's settings with forge calibrate PRIOR ... --write")
    if body.preset != "cpu":
        raise SystemExit(f"--prior-settings: {settings_path(prior)} holds settings over the {body.preset!r} "
                         "preset; the FORGE starts here fine-tune over the 'cpu' preset")
    merged = dict(body.settings)
    merged.update(dict(overrides))
    return tuple(merged.items())


def run_cell(cell: Cell, progress_queue: Any = None) -> str:
    """Train one cell and return its result as a JSON line (runs in a worker process)."""
    import torch

    from forge.adapt.finetune import SFFineTuner
    from forge.adapt.reward_env import CandidateReward
    from forge.adapt.sac import sac_policy, train_sac
    from forge.prior import SkillPrior
    from forge.rewards import RewardProgram
    from forge.software import software
    from forge.tasks import evaluate

    torch.set_num_threads(1)
    task = cell_task(cell)
    source = Path(cell.reward_file).read_text() if cell.reward_file else (task.starter_dir / f"{cell.reward}.py").read_text()
    reward = CandidateReward(task, RewardProgram.from_source(source, task))
    marks = sorted(set(cell.checkpoints))
    budget = marks[-1]
    result = CellResult(cell, software=software())
    clock = {"t0": time.perf_counter(), "eval": 0.0, "steps": 0, "reported": 0}
    holder: dict[str, Any] = {}

    scale = SkillPrior.load(cell.prior).actor.obs_scale.numpy() if cell.prior else None

    def score(steps: int) -> None:
        t = time.perf_counter()
        ev = evaluate(task, holder["policy"](), cell.eval_episodes, seed=10_000, pose_scale=scale)
        held = sum(ev.held_pose) if scale is not None else None
        kept = holder.get("kept_from", lambda: None)()
        # a replaced policy is scored too, on the same episodes, so a study sees what the choice was worth
        current = None if kept is None else evaluate(task, holder["current"](), cell.eval_episodes, seed=10_000).fitness
        done = time.perf_counter()
        result.marks.append(Mark(steps, ev.fitness, ev.mean_length, t - clock["t0"] - clock["eval"], held, kept,
                                 current, list(ev.episode_fitness)))
        clock["eval"] += done - t

    def on_step(n: int) -> None:
        clock["steps"] += n
        if clock["steps"] in marks:
            score(clock["steps"])
        if progress_queue is not None and clock["steps"] - clock["reported"] >= 250:
            progress_queue.put(clock["steps"] - clock["reported"])
            clock["reported"] = clock["steps"]

    config = cell_config(cell)
    if cell.start in SCRATCH:
        result.settings = config.recorded()
        holder["policy"] = lambda: sac_policy(holder["model"])
        train_sac(task, reward, None, budget, config, cell.seed, "cpu", on_step,
                  on_model=lambda m: holder.__setitem__("model", m), algorithm=cell.start)
    else:
        prior = SkillPrior.load(cell.prior)
        tuner = SFFineTuner(prior, task, reward, config, seed=cell.seed)
        result.settings = tuner.cfg.recorded()  # as the fine-tuner resolved them for the task
        result.skill_r2, result.skill_fit, result.start_used = float(tuner.fit.r2), dict(tuner.initial_fit), tuner.start
        holder["policy"] = tuner.returned_policy  # with keep_best_window: what a child ending here returns
        holder["kept_from"] = lambda: getattr(tuner.keeper and tuner.keeper.choice(), "env_steps", None)
        holder["current"] = tuner.policy
        if 0 in marks:
            score(0)
        metrics = tuner.train(budget, on_step).metrics
        result.held_episodes, result.episodes = int(metrics["held_episodes"]), len(metrics["episodes"])
        result.pose_probes = metrics["pose_probes"] or None
        result.keep_best = metrics.get("keep_best")
    if progress_queue is not None and clock["steps"] > clock["reported"]:
        progress_queue.put(clock["steps"] - clock["reported"])
    return result.to_json()


def read_results(path: Path) -> list[dict[str, Any]]:
    """Every complete line of the results file (a line cut short by a kill is ignored)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def append_line(path: Path, line: str) -> None:
    with open(path, "a") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())


def _fmt(values: list[float], decimals: int = 2) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.{decimals}f}"
    return f"{statistics.mean(values):.{decimals}f} ± {statistics.stdev(values):.{decimals}f}"


def first_reached(marks: list[dict[str, Any]], threshold: float) -> dict[str, Any] | None:
    """The first mark (in env steps) whose fitness is at least ``threshold``, or None."""
    return next((m for m in sorted(marks, key=lambda m: m["env_steps"]) if m["fitness"] >= threshold), None)


def summarise(rows: list[dict[str, Any]], threshold: float) -> str:
    """Mean ± std per reward, start and checkpoint; how many seeds reach ``threshold`` (fitness units) and,
    when most do, the median train wall-clock and env steps to the first checkpoint that does (a seed
    that never reaches it counts as never, which is why no median is given unless most seeds reach it)."""
    if not rows:
        return "no finished cells yet"
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for row in rows:
        c = row["cell"]
        scratch = c["start"] in SCRATCH
        label = c["start"] + ("" if not c["overrides"] or scratch else " " + ",".join(f"{k}={v}" for k, v in c["overrides"]))
        prior = "" if scratch else Path(c["prior"]).name
        groups.setdefault((c["reward"], label, prior), []).append(row)
    steps = sorted({m["env_steps"] for row in rows for m in row["marks"]})
    fitness = {key: [[m["fitness"] for row in members for m in row["marks"] if m["env_steps"] == s] for s in steps]
               for key, members in groups.items()}  # per group, the seeds' fitness at each checkpoint
    decimals = decimals_for([statistics.mean(v) for columns in fitness.values() for v in columns if v])
    out = ["| reward | start | prior | seeds | " + " | ".join(f"{s / 1000:g}K" for s in steps)
           + f" | to {threshold:g} (train s, env steps) |",
           "|---" * (5 + len(steps)) + "|"]
    for (reward, label, prior), members in sorted(groups.items()):
        cells = [_fmt(v, decimals) for v in fitness[(reward, label, prior)]]
        hits = [first_reached(row["marks"], threshold) for row in members]
        times = [math.inf if h is None else h["train_wall_s"] for h in hits]
        env_steps = [math.inf if h is None else h["env_steps"] for h in hits]
        reached = sum(h is not None for h in hits)
        when = f"{reached}/{len(hits)} seeds"
        if reached * 2 > len(hits):
            when += f", median {statistics.median(times):.0f} s, {statistics.median(env_steps) / 1000:g}K steps"
        seeds = ",".join(str(row["cell"]["seed"]) for row in sorted(members, key=lambda r: r["cell"]["seed"]))
        out.append(f"| {reward} | {label} | {prior} | {seeds} | " + " | ".join(cells) + f" | {when} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default=TASK, help="task name (built in, or registered by --task-file)")
    parser.add_argument("--task-file", dest="task_files", action="append", default=[], help="file that registers tasks")
    parser.add_argument("--task-option", dest="task_options", action="append", default=[], metavar="KEY=VALUE",
                        help="option of a built-in task, e.g. fitness_horizon=full")
    parser.add_argument("--prior", default=None, help="prior directory (default: the shipped quickstart prior)")
    parser.add_argument("--starts", nargs="+", choices=STARTS, default=list(STARTS))
    parser.add_argument("--rewards", nargs="+", default=None, help="starter names of the task (cheetah-run: "
                        + ", ".join(REWARDS) + ")")
    parser.add_argument("--reward-file", dest="reward_files", action="append", default=[],
                        help="reward program file (repeatable); replaces --rewards")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--checkpoints", nargs="+", type=int, default=[2500, 5000, 10_000, 20_000])
    parser.add_argument("--eval-episodes", type=int, default=2)
    parser.add_argument("--threshold", type=float, default=1.5, help="fitness for the time-to-reach column")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--prior-settings", action="store_true",
                        help="start the FORGE starts from the settings forge calibrate --write stored with the prior")
    parser.add_argument("--out", default="learning_curves.jsonl", help="results file (JSON lines; resumed)")
    parser.add_argument("--summary", default=None, metavar="FILE", help="only print the tables of FILE")
    args = parser.parse_args(argv)

    if args.summary:
        print(summarise(read_results(Path(args.summary)), args.threshold))
        return
    from forge.quickstart import packaged_prior
    from forge.software import rows_made_otherwise, software

    if args.task != TASK and not args.prior and any(s not in SCRATCH for s in args.starts):
        raise SystemExit(f"--prior is needed for the starts prior and fresh on {args.task}")
    prior = str(Path(args.prior).resolve()) if args.prior else str(packaged_prior())
    overrides = parse_overrides(args.overrides)
    if args.prior_settings:
        overrides = with_prior_settings(prior, overrides)
    marks = tuple(sorted(set(args.checkpoints)))
    task_files = tuple(str(Path(f).resolve()) for f in args.task_files)
    if args.reward_files:
        rewards = [(Path(f).stem, str(Path(f).resolve())) for f in args.reward_files]
    else:
        rewards = [(name, "") for name in (args.rewards or (REWARDS if args.task == TASK else []))]
    if not rewards:
        raise SystemExit(f"name the rewards to train: --reward-file FILE or --rewards STARTER (of {args.task})")
    cells = []
    for reward, reward_file in rewards:
        for start in args.starts:
            for seed in args.seeds:
                fine = start not in SCRATCH
                cells.append(Cell(reward, start, seed, prior if fine else "", ((0,) + marks) if fine else marks,
                                  args.eval_episodes, overrides if fine else (), args.task, reward_file, task_files,
                                  parse_overrides(args.task_options)))
    out = Path(args.out)
    finished = read_results(out)
    changed = changed_since(finished, cells)
    if changed:
        raise SystemExit(f"{out} holds {len(changed)} finished cell(s) of this study made under other settings than "
                         "this code runs them with, and new cells would be put beside them in one table:\n  "
                         + "\n  ".join(changed) + "\npass another --out, or remove those lines to make them again")
    keys = {c.key() for c in cells}
    stale, changes = rows_made_otherwise([r for r in finished if r["key"] in keys], software())
    if stale:
        print(f"{out}: {stale} finished cell(s) of this study were made under other software ({'; '.join(changes)}); "
              "they are kept and the tables put new cells beside them", file=sys.stderr)
    done = {row["key"] for row in finished}
    todo = [c for c in cells if c.key() not in done]
    print(f"{len(cells) - len(todo)} of {len(cells)} cells already in {out}; running {len(todo)}", file=sys.stderr)
    if todo:
        _run(todo, out, args.workers)
    print(summarise([r for r in read_results(out) if r["key"] in keys], args.threshold))


def _run(todo: list[Cell], out: Path, workers: int) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from forge.stopping import die_with_parent  # a killed study takes its workers with it

    total = sum(max(c.checkpoints) for c in todo)
    ctx = get_context("spawn")
    progress_queue = ctx.Manager().Queue()
    with Progress(TextColumn("[bold]cells {task.fields[cells]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("env steps"), TimeRemainingColumn()) as bar, \
            ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx, initializer=die_with_parent) as pool:
        task = bar.add_task("steps", total=total, cells=f"0/{len(todo)}")
        futures = {pool.submit(run_cell, c, progress_queue): c for c in todo}
        finished = 0
        pending = set(futures)
        while pending:
            try:
                bar.advance(task, progress_queue.get(timeout=0.5))
            except queue_module.Empty:
                pass
            for f in [f for f in pending if f.done()]:
                pending.discard(f)
                append_line(out, f.result())
                finished += 1
                bar.update(task, cells=f"{finished}/{len(todo)}")
        while not progress_queue.empty():
            bar.advance(task, progress_queue.get())


if __name__ == "__main__":
    main()
