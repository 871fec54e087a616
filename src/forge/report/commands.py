"""``forge report RUN``: write report.html and fitness.png for a (finished or running) run."""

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
        run: Path = typer.Argument(..., help="Run directory of forge evolve."),
        out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default RUN/report.html)."),
    ) -> None:
        """Fitness per generation, every individual, the lineage tree and the winning rewards with diffs."""
        from forge.report.html import build_report

        try:
            path = build_report(run, out)
        except ForgeError as exc:
            console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(2) from None
        console.print(f"report: {path}")
        print(path)
