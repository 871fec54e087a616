"""``forge report DIR``: report.html for a (finished or running) run, for a whole experiment, or for
several experiments of one task pooled into one page."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from forge.cli.console import console, guard
from forge.errors import ForgeError



def register(app: typer.Typer) -> None:
    @app.command("report")
    def report_command(
        runs: List[Path] = typer.Argument(
            ..., help="Run directory of forge evolve, or experiment directory of forge experiment (several "
                      "experiments of one task make one pooled page)."),
        out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default RUN/report.html)."),
    ) -> None:
        """A run: fitness per generation, individuals, lineage, winning rewards. An experiment: methods
        side by side with CIs, curves, performance profile, costs."""
        from forge.experiment.store import ExperimentStore
        from forge.report.html import build_report

        def build() -> Path:
            experiments = [ExperimentStore(r).exists() for r in runs]
            if all(experiments):
                from forge.report.experiment_html import build_experiment_report

                return build_experiment_report(runs, out)
            if len(runs) == 1:
                return build_report(runs[0], out)
            lone = ", ".join(str(r) for r, is_exp in zip(runs, experiments) if not is_exp)
            raise ForgeError(f"only experiment directories can share a report, and {lone} is not one "
                             "(report a run directory on its own)")

        path = guard(build)
        console.print(f"report: {path}")
        print(path)
