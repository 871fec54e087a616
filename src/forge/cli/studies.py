"""``forge replay`` and ``forge retrain-best``: the paper's studies over a finished run."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

from forge.cli.console import console, out



def _ints(text: Optional[str], what: str) -> Optional[list[int]]:
    from forge.errors import ConfigError

    if text is None:
        return None
    try:
        return [int(float(x)) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{what} must be comma-separated integers, got {text!r}") from None


def _print_stage(chain: Any, k: int, result: Any) -> None:
    fit = f"[red]failed[/] {result.error.splitlines()[0][:120]}" if result.error else f"fitness {result.fitness:.4g}"
    console.print(f"{chain.name} stage {k + 1}/{len(chain.stages)} ({chain.stages[k].reward_id}, "
                  f"{chain.stages[k].budget:,} steps): {fit}")


def print_summary(summary: dict[str, Any], title: str) -> None:
    table = Table(title=title)
    for col in ("group", "runs", "IQM [95 % CI]", "mean", "per seed"):
        table.add_column(col)
    for name, g in summary["groups"].items():
        table.add_row(name, str(len(g["scores"])), f"{g['iqm']['value']:.3g} [{g['iqm']['low']:.3g}, {g['iqm']['high']:.3g}]",
                      f"{g['mean']['value']:.3g}", ", ".join(f"{x:.3g}" for x in g["scores"]))
    out.print(table)


def register(app: typer.Typer) -> None:
    from forge.cli.console import guard
    from forge.evolution.resume import executor_overrides
    from forge.experiment.spec import parse_seeds

    @app.command("replay")
    def replay_command(
        run: Path = typer.Argument(..., help="Run directory of forge evolve."),
        mode: str = typer.Option("forward,shuffle,skip", "--mode", help="forward, shuffle, skip (comma-separated)."),
        indices: Optional[str] = typer.Option(None, "--indices", help="Stages skip keeps, e.g. 0,3,6 (default: first, middle, last)."),
        seeds: str = typer.Option("0,1,2", "--seeds", help="Seeds per mode: 0,1,2 or 0-4."),
        executor: Optional[str] = typer.Option(None, "--executor", help="serial or ray (default: the run's)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address."),
    ) -> None:
        """Retrain the winning reward sequence in order, shuffled or with stages skipped, at a fixed total budget."""
        from forge.studies import replay

        def go() -> None:
            modes = [m.strip() for m in mode.split(",") if m.strip()]
            summary = replay(run, modes, parse_seeds(seeds), _ints(indices, "--indices"), on_stage=_print_stage,
                             executor_overrides=executor_overrides(executor, ray_address))
            print_summary(summary, f"replay of {summary['winner']} ({' -> '.join(summary['sequence'])}), "
                                   f"{summary['total_env_steps']:,} env steps per chain")
            console.print(f"summary: {Path(run) / 'studies' / 'replay' / 'summary.json'}")

        guard(go)

    @app.command("retrain-best")
    def retrain_command(
        run: Path = typer.Argument(..., help="Run directory of forge evolve."),
        budgets: str = typer.Option(..., "--budgets", help="Env steps, comma-separated (e.g. 500000,3500000)."),
        init: str = typer.Option("prior", "--init", help="prior (FORGE learner from π0/ψ0) or scratch (SB3 SAC)."),
        seeds: str = typer.Option("0,1,2", "--seeds", help="Seeds: 0,1,2 or 0-4."),
        prior: Optional[Path] = typer.Option(None, "--prior", help="Skill prior for --init prior (default: the run's)."),
        executor: Optional[str] = typer.Option(None, "--executor", help="serial or ray (default: the run's)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address."),
    ) -> None:
        """Train the run's best reward alone, from π0 or from scratch, at each budget."""
        from forge.studies import retrain_best

        def go() -> None:
            summary = retrain_best(run, _ints(budgets, "--budgets") or [], init, parse_seeds(seeds), prior=prior,
                                   on_stage=_print_stage, executor_overrides=executor_overrides(executor, ray_address))
            print_summary(summary, f"retraining {summary['reward']}")
            console.print(f"summary: {Path(run) / 'studies' / 'retrain-best' / 'summary.json'}")

        guard(go)
