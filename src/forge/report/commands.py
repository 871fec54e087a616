"""``forge report DIR``: report.html for a (finished or running) run, or for a whole experiment."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

from forge.errors import ForgeError

console = Console(stderr=True)


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report_command(
        run: Path = typer.Argument(..., help="Run directory of forge evolve, or experiment directory of forge experiment."),
        out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default RUN/report.html)."),
    ) -> None:
        """A run: fitness per generation, individuals, lineage, winning rewards. An experiment: methods
        side by side with CIs, curves, performance profile, costs."""
        from forge.experiment.store import ExperimentStore
        from forge.report.html import build_report

        try:
            if ExperimentStore(run).exists():
                from forge.report.experiment_html import build_experiment_report

                path = build_experiment_report(run, out)
            else:
                path = build_report(run, out)
        except ForgeError as exc:
            console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(2) from None
        console.print(f"report: {path}")
        print(path)
