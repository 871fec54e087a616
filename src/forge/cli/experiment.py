"""``forge experiment``: start a method × variant × seed grid; ``resume`` and ``status`` of one."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from rich.table import Table

from forge.cli.console import console, out



def _split(value: Optional[str]) -> Optional[list[str]]:
    return [v.strip() for v in value.split(",") if v.strip()] if value else None


def register(app: typer.Typer) -> None:
    from forge.cli.console import guard

    group = typer.Typer(
        help="Grids of methods × variants × seeds, each cell an ordinary run directory; resumable cell by cell.",
        invoke_without_command=True, no_args_is_help=False)
    app.add_typer(group, name="experiment")

    @group.callback()
    def experiment_command(
        ctx: typer.Context,
        spec_file: Optional[Path] = typer.Option(None, "--spec", help="YAML file with task, methods, seeds, settings, variants."),
        task: Optional[str] = typer.Option(None, "--task", help="Task name (see forge tasks)."),
        prior: Optional[Path] = typer.Option(None, "--prior", help="Skill prior directory (forge pretrain)."),
        methods: Optional[str] = typer.Option(
            None, "--methods", help="Comma-separated methods; LABEL=METHOD names a copy (revolve-10x=revolve-auto)."),
        seeds: Optional[str] = typer.Option(None, "--seeds", help="Seeds: 0,1,2 or 0-4 (default 0,1,2)."),
        designer: Optional[str] = typer.Option(None, "--designer", help="llm, mutate or scripted (as forge evolve)."),
        budget: Optional[int] = typer.Option(None, "--budget", help="Env steps per individual for every cell."),
        generations: Optional[int] = typer.Option(None, "--generations", help="Generations of every cell."),
        population: Optional[int] = typer.Option(None, "--population", help="Individuals per generation."),
        set_: Optional[List[str]] = typer.Option(
            None, "--set", help="key=value for every cell, or LABEL:key=value for one method's cells (repeatable)."),
        variant: Optional[List[str]] = typer.Option(
            None, "--variant", help="NAME:key=value adds a variant (repeatable; one NAME may take several)."),
        config: Optional[Path] = typer.Option(None, "--config", help="forge evolve YAML settings for every cell."),
        cell_workers: Optional[int] = typer.Option(None, "--cell-workers", help="Cells at once as Ray tasks (default 1: in order)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster for --cell-workers > 1."),
        out: Optional[Path] = typer.Option(None, "--out", help="Experiment directory (default experiments/<task>-<time>)."),
        report: bool = typer.Option(True, "--report/--no-report", help="Write EXP/report.html at the end."),
    ) -> None:
        """Run a grid of methods × variants × seeds; each cell is EXP/<method>/<variant>/seed-N."""
        if ctx.invoked_subcommand is not None:
            return

        def go() -> None:
            import dataclasses
            import time

            from forge.errors import ConfigError
            from forge.cli.evolution import _task_files
            from forge.experiment.runner import run_experiment
            from forge.experiment.view import RichExperimentObserver
            from forge.experiment.spec import ExperimentSpec, parse_variants

            cli_settings = [f"{k}={v}" for k, v in (("budget", budget), ("generations", generations),
                                                     ("population", population)) if v is not None]
            fields = {
                "task": task, "prior": str(prior) if prior else None, "methods": _split(methods),
                "seeds": seeds, "designer": designer, "config_file": str(config) if config else None,
                "cell_workers": cell_workers, "ray_address": ray_address,
            }
            if spec_file:
                spec = ExperimentSpec.from_yaml(spec_file, **fields)
            else:
                if not task or not methods:
                    raise ConfigError("pass --task and --methods (or --spec FILE.yaml); see docs/experiments.md")
                spec = ExperimentSpec.from_dict({k: v for k, v in fields.items() if v is not None})
            extra = [*cli_settings, *(set_ or [])]
            files = tuple(_task_files(ctx))
            changes: dict = {"task_files": files} if files else {}
            if extra:
                changes["settings"] = (*spec.settings, *extra)
            if variant:
                changes["variants"] = parse_variants(variant)
            spec = dataclasses.replace(spec, **changes) if changes else spec
            root = out or Path("experiments") / f"{spec.task}-{time.strftime('%Y%m%d-%H%M%S')}"
            try:
                run_experiment(spec, root, observer=RichExperimentObserver(console))
            finally:
                _maybe_report(root, report)

        guard(go)

    @group.command("resume")
    def resume_command(
        root: Path = typer.Argument(..., help="Experiment directory of a killed or interrupted forge experiment."),
        cell_workers: Optional[int] = typer.Option(None, "--cell-workers", help="Cells at once as Ray tasks."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address."),
        report: bool = typer.Option(True, "--report/--no-report", help="Write EXP/report.html at the end."),
    ) -> None:
        """Continue an experiment: finished cells are skipped, unfinished ones continue where they stopped."""
        from forge.experiment.runner import resume_experiment
        from forge.experiment.view import RichExperimentObserver

        def go() -> None:
            try:
                resume_experiment(root, cell_workers=cell_workers, ray_address=ray_address,
                                  observer=RichExperimentObserver(console))
            finally:
                _maybe_report(root, report)

        guard(go)

    @group.command("status")
    def status_command(root: Path = typer.Argument(..., help="Experiment directory.")) -> None:
        """Every cell's status, generation and best fitness so far."""
        from forge.experiment.store import cell_states

        def go() -> None:
            table = Table(title=str(root))
            for col in ("cell", "status", "generation", "best", "error"):
                table.add_column(col, overflow="fold")
            states = cell_states(root)
            for s in states:
                table.add_row(s.cell.path, s.status, f"{s.generation}/{s.generations}",
                              "-" if s.best is None else f"{s.best:.4g}", (s.error or "").splitlines()[0] if s.error else "")
            out.print(table)
            done = sum(s.status == "finished" for s in states)
            console.print(f"{done}/{len(states)} cells finished")

        guard(go)


def _maybe_report(root: Path, wanted: bool) -> None:
    """Write the experiment report when any cell has a generation to show (never hides the run's own error)."""
    if not wanted:
        return
    from forge.errors import ForgeError
    from forge.experiment.store import ExperimentStore
    from forge.report.experiment_html import build_experiment_report

    if not ExperimentStore(root).exists():
        return
    try:
        path = build_experiment_report(root)
    except ForgeError as exc:
        console.print(f"[dim]no report yet: {exc}[/]")
        return
    console.print(f"experiment report: [bold]{path}[/]")
