"""``forge calibrate``: choose a body's fine-tuning settings and store them with its prior."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    from forge.cli.console import console, guard, out

    @app.command("calibrate")
    def calibrate_command(
        ctx: typer.Context,
        prior: Path = typer.Argument(..., help="Prior directory written by forge pretrain."),
        task: str = typer.Option(..., "--task", help="Task to fine-tune on (one of the prior's body)."),
        reward_file: Path = typer.Option(..., "--reward-file", help="Reward program to fine-tune under (the body's standard reward)."),
        out_dir: Path = typer.Option(..., "--out", help="Study folder: spec.json and cells.jsonl; the same command resumes it."),
        candidate: Optional[List[str]] = typer.Option(
            None, "--candidate",
            help="NAME or NAME:key=value,key=value (adapt settings over the preset); repeatable. Default: preset, "
                 "slower-actor, keep-start, probe-best, probe-same. The preset itself is always tried first."),
        seed: Optional[List[int]] = typer.Option(None, "--seed", help="Fine-tuning seed; repeatable (default 0 1 2)."),
        budget: int = typer.Option(5000, "--budget", help="Env steps per cell: the budget your runs give each child."),
        eval_episodes: Optional[int] = typer.Option(None, "--eval-episodes", help="Evaluation episodes per cell (default: the task's)."),
        preset: str = typer.Option("cpu", "--preset", help="The adapt preset the candidates override."),
        task_option: Optional[List[str]] = typer.Option(None, "--task-option", help="key=value option of the task's factory; repeatable."),
        executor: str = typer.Option("serial", "--executor", help="serial (one cell at a time) or ray (cells in parallel)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address (with --executor ray)."),
        cpus_per_candidate: Optional[float] = typer.Option(None, "--cpus-per-candidate", help="Cores each cell holds (1)."),
        gpus_per_candidate: float = typer.Option(0.0, "--gpus-per-candidate", help="GPUs each Ray cell holds (e.g. 0.5)."),
        rule: str = typer.Option(
            "steady", "--rule",
            help="How to choose: steady (the best mean, or when the seeds leave it level with others, the one of "
                 "those with the best worst seed), mean (the best mean) or worst (the best worst seed). A finished "
                 "study chooses again without training."),
        write: bool = typer.Option(False, "--write", help="Store the chosen settings in PRIOR/finetune_settings.json."),
        as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    ) -> None:
        """Fine-tune π0/ψ0 with a few candidate settings × seeds; pick the steadiest good one for this body."""

        def run() -> None:
            from rich.table import Table

            from forge.adapt.body_settings import BodySettings, settings_path, write_body_settings
            from forge.cli.evolution import _task_files
            from forge.evolution.config import ExecutorConfig
            from forge.studies.calibration import ZERO_SHOT, DEFAULT_CANDIDATES, CalibrationSpec, parse_candidate
            from forge.studies.calibration import check_rule, explain, reward_digest, separation, table_rows
            from forge.studies.calibration import run_calibration
            from forge.errors import ConfigError
            from forge.evolution.settings import parse_overrides
            from forge.prior.artifact import MANIFEST
            from forge.prior.progress import ProgressBar

            if not (prior / MANIFEST).is_file():
                raise ConfigError(f"{prior} holds no finished skill prior (no {MANIFEST}); make one with forge pretrain")
            if not reward_file.is_file():
                raise ConfigError(f"reward file {reward_file} does not exist")
            check_rule(rule)
            candidates = [parse_candidate(c) for c in candidate] if candidate else list(DEFAULT_CANDIDATES)
            if "preset" not in [c.name for c in candidates]:
                candidates.insert(0, DEFAULT_CANDIDATES[0])
            source = reward_file.read_text(encoding="utf-8")
            spec = CalibrationSpec(task=task, reward_sha256=reward_digest(source), candidates=tuple(candidates),
                                   seeds=tuple(seed) if seed else (0, 1, 2), budget=budget, preset=preset,
                                   eval_episodes=eval_episodes, task_options=dict(parse_overrides(task_option or [])))
            bar = ProgressBar(spec.env_steps, "calibrate", enabled=not as_json)
            finished_steps, running = [0], {}

            def advance(kind: str, ident: str, steps: int) -> None:  # executor events: steps of one cell so far
                running[ident] = steps
                bar.update(finished_steps[0] + sum(running.values()),
                           info=f"{len(spec.candidates)} settings x {len(spec.seeds)} seeds")

            def finished(row: dict) -> None:
                finished_steps[0] += 0 if row["candidate"] == ZERO_SHOT else spec.budget
                running.pop(f"{row['candidate']}.seed{row['seed']}", None)
                what = f"{row['fitness']:.3f}" if row["error"] is None else f"failed: {row['error'].splitlines()[0]}"
                console.print(f"  {row['candidate']} seed {row['seed']}: {what}")

            try:
                executor_config = ExecutorConfig(kind=executor, ray_address=ray_address,
                                                 gpus_per_candidate=gpus_per_candidate,
                                                 **({"cpus_per_candidate": cpus_per_candidate} if cpus_per_candidate else {}))
                result = run_calibration(prior, spec, source, out_dir, executor_config=executor_config,
                                         task_files=_task_files(ctx), on_cell=finished, on_event=advance)
            except KeyboardInterrupt:
                bar.close()
                console.print(f"[yellow]stopped; finished cells are in {out_dir}; the same command resumes[/]")
                raise typer.Exit(130) from None
            bar.close()
            best = result.chosen(rule)
            apart = separation(result.summaries, best)
            command = "forge " + " ".join(shlex.quote(a) for a in sys.argv[1:])
            if write:
                chosen = BodySettings(preset=spec.preset, settings=best.candidate.overrides(),
                                      calibration=result.record(command, rule))
                write_body_settings(prior, chosen)
            if as_json:
                zero = result.zero_shot
                print(json.dumps({"rule": rule, "chosen": best.candidate.name, "env_steps": spec.env_steps,
                                  "candidates": [s.to_dict() for s in result.summaries],
                                  "zero_shot": None if zero is None else zero.to_dict(),
                                  "separation": None if apart is None else apart.to_dict(),
                                  "written": str(settings_path(prior)) if write else None}, indent=2))
                return
            table = Table(title=f"fine-tuning settings for {task} ({spec.budget:,} env steps, fitness per seed)")
            for col in ("candidate", "settings", "per seed", "mean ± std", "worst"):
                table.add_column(col)
            for row in table_rows(result.summaries, result.zero_shot, best.candidate.name):
                table.add_row(*row)
            out.print(table)
            out.print(f"chosen: [bold]{best.candidate.name}[/] ({best.candidate.describe()}); "
                      f"the calibration cost {spec.env_steps:,} env steps")
            why = explain(result.summaries, best, rule)
            if why is not None:
                out.print(f"[yellow]{why}[/]")
            if write:
                out.print(f"wrote {settings_path(prior)}: runs with --prior {prior} now fine-tune with these settings "
                          "(--set adapt.KEY=... still overrides them)")
            else:
                out.print("pass --write to store them with the prior")

        guard(run)
