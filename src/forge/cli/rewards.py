"""``forge reward check``: validate and trial-run one reward program from the command line.

The same pipeline the evolution loop uses, so a researcher can test a hand-written reward, or see
why an LLM's reply was rejected, before spending a run on it. Exit status 0 means accepted; 1 means
the program was rejected; 2 means the command itself could not run (unknown task, missing file).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
from rich.table import Table
from rich.text import Text

from forge.cli.console import console, out
from forge.errors import ForgeError


def register(app: typer.Typer) -> None:
    """Add the ``reward`` command group to the ``forge`` app."""
    group = typer.Typer(help="Reward programs: check one before a run uses it.", no_args_is_help=True)

    @group.command("check")
    def check_command(
        file: Path = typer.Argument(..., help="A .py file or a raw LLM reply that defines compute_reward."),
        task: str = typer.Option(..., "--task", "-t", help="Task whose reward inputs the program reads."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
        samples: int = typer.Option(5, "--samples", min=1, help="Sample states to show the reward on."),
        timeout: float = typer.Option(5.0, "--timeout", min=0.1, help="Trial wall-clock limit, seconds."),
        memory_mb: int = typer.Option(2048, "--memory-mb", min=16, help="Trial memory limit, MB."),
    ) -> None:
        """Validate and trial-run FILE on real states of TASK; exit 0 only if it is accepted."""
        code, report = check_file(file, task, samples=samples, timeout_s=timeout, memory_mb=memory_mb)
        if as_json:
            print(json.dumps(report, indent=2, ensure_ascii=False))
        else:
            _print_report(report, code)
        raise typer.Exit(code)

    app.add_typer(group, name="reward")


def check_file(
    file: Path, task_name: str, *, samples: int = 5, timeout_s: float = 5.0, memory_mb: int = 2048
) -> tuple[int, dict[str, Any]]:
    """Run the check; return the exit status and a JSON-ready report (the ``--json`` output)."""
    from forge.rewards import RewardError, RewardProgram

    report: dict[str, Any] = {
        "ok": False,
        "error": None,
        "stage": None,
        "lineno": None,
        "details": "",
        "task": task_name,
        "file": str(file),
        "arg_names": [],
        "components": [],
        "dropped_components": [],
        "reward_sample": [],
        "component_sample": {},
        "vectorised": None,
    }
    try:
        from forge.tasks import get_task

        task = get_task(task_name)
        if not file.is_file():
            raise ForgeError(f"reward file {file} does not exist; pass a .py file or a saved LLM reply")
        text = file.read_text(encoding="utf-8", errors="replace")
        program = RewardProgram.from_source(text, task, timeout_s=timeout_s, memory_mb=memory_mb)
    except RewardError as exc:
        report.update(error=str(exc), stage=exc.stage, lineno=exc.lineno, details=exc.details)
        return 1, report
    except ForgeError as exc:
        report.update(error=str(exc))
        return 2, report
    trial = program.trial
    assert trial is not None
    report.update(
        ok=True,
        arg_names=list(program.arg_names),
        components=list(program.component_names),
        dropped_components=list(program.dropped_components),
        reward_sample=list(trial.rewards[:samples]),
        component_sample={k: list(v[:samples]) for k, v in trial.components.items()},
        vectorised=trial.layout is not None,
        source=program.source,
    )
    return 0, report


def _print_report(report: dict[str, Any], code: int) -> None:
    if code == 2:
        console.print(Text.assemble(("error: ", "bold red"), report["error"] or "unknown error"))
        return
    if not report["ok"]:
        stage = f" at {report['stage']}" if report["stage"] else ""
        out.print(Text.assemble(("rejected", "bold red"), f"{stage}: ", report["error"] or "unknown error"))
        if report["details"]:
            out.print(Text(report["details"].rstrip(), style="dim"))
        return
    args = ", ".join(report["arg_names"])
    out.print(Text.assemble(("accepted", "bold green"), f": compute_reward({args}) on {report['task']}"))
    vec = "yes (relabeling uses one batched call)" if report["vectorised"] else "no (relabeling runs per row)"
    out.print(f"vectorised: {vec}")
    if report["dropped_components"]:
        out.print(f"[yellow]ignored non-numeric components:[/] {', '.join(report['dropped_components'])}")
    table = Table(title="reward on sample states")
    table.add_column("state", justify="right")
    table.add_column("reward", justify="right")
    for name in report["components"]:
        table.add_column(name, justify="right", overflow="fold")
    for i, reward in enumerate(report["reward_sample"]):
        row = [str(i), f"{reward:.4g}"]
        row += [f"{report['component_sample'][k][i]:.4g}" for k in report["components"]]
        table.add_row(*row)
    out.print(table)

