"""The ``forge`` command line. Thin: each command parses its options and calls the library."""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path
from typing import Callable, List, Optional, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from forge.errors import ForgeError, Interrupted

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="FORGE: evolve reward programs with an LLM while policies inherit and fine-tune a skill prior.",
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)
out = Console()
T = TypeVar("T")


@app.callback()
def _global(
    task_file: Optional[List[Path]] = typer.Option(
        None, "--task-file", help="Python file that registers your own task(s); may be repeated."
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    files = list(task_file or []) + [Path(p) for p in os.environ.get("FORGE_TASK_FILES", "").split(os.pathsep) if p]
    if files:
        from forge.tasks import load_task_file

        for path in files:
            _guard(lambda: load_task_file(path))


def _guard(fn: Callable[[], T]) -> T:
    """Run ``fn``; a :class:`ForgeError` becomes one red sentence and exit status 2, not a traceback
    (an :class:`~forge.errors.Interrupted` job one yellow sentence and status 130)."""
    try:
        return fn()
    except Interrupted as exc:
        console.print(f"[yellow]{exc}[/]")
        raise typer.Exit(130) from None
    except ForgeError as exc:
        console.print(f"[bold red]error:[/] {exc}")
        raise typer.Exit(2) from None


@app.command("tasks")
def tasks_command(as_json: bool = typer.Option(False, "--json", help="Print a JSON list instead of a table.")) -> None:
    """List every task: env id, dimensions, episode length, embodiment, reward inputs, fitness."""
    from forge.tasks import list_tasks

    summaries = [t.summary() for t in list_tasks()]
    if as_json:
        out.print_json(json.dumps(summaries)) if sys.stdout.isatty() else print(json.dumps(summaries, indent=2))
        return
    table = Table(title="FORGE tasks")
    for col in ("name", "env id", "obs", "act", "steps", "embodiment", "reward inputs", "fitness"):
        table.add_column(col, overflow="fold")
    for s in summaries:
        table.add_row(
            s["name"], s["env_id"], str(s["obs_dim"]), str(s["act_dim"]), str(s["max_steps"]),
            s["embodiment"], ", ".join(s["reward_inputs"]), s["fitness"],
        )
    out.print(table)


@app.command("quickstart")
def quickstart_command(
    out: Optional[Path] = typer.Option(None, "--out", help="Run directory (default: runs/quickstart-<time>)."),
    seed: int = typer.Option(0, "--seed", help="Run seed: proposals, island draws and fine-tuning (the prior stays the same)."),
) -> None:
    """Evolve rewards for cheetah-run on a small shipped or cached prior: 3 generations, a few minutes."""

    def run() -> None:
        from forge.quickstart import QuickstartSettings, run_quickstart

        summary = run_quickstart(out, settings=QuickstartSettings(seed=seed), console=console)
        best = summary["best_fitness_per_generation"]
        out_line = ", ".join(f"gen {i}: {b:.3f}" if b is not None else f"gen {i}: -" for i, b in enumerate(best))
        console.print(f"best fitness (forward velocity, m/s) per generation: {out_line}")
        console.print(f"finished in {summary['wall_time_s'] / 60:.1f} min with the {summary['designer']} designer")
        console.print(f"report: [bold]{summary['report']}[/]")

    _guard(run)


COMMAND_MODULES: tuple[str, ...] = (
    "forge.rewards.commands",
    "forge.designers.commands",
    "forge.prior.commands",
    "forge.adapt.commands",
    "forge.evolution.commands",
    "forge.experiment.commands",
    "forge.studies.commands",
    "forge.report.commands",
)
"""Modules that add commands to ``app``; each defines ``register(app: typer.Typer)``."""


_loaded = False


def build_app() -> typer.Typer:
    """The full ``forge`` app with every package's commands (what tests drive with ``CliRunner``)."""
    global _loaded
    if not _loaded:
        _load_commands()
        _loaded = True
    return app


def _load_commands() -> None:
    from importlib import import_module

    for module in COMMAND_MODULES:
        try:
            mod = import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):  # that part is not in this build
                continue
            raise
        mod.register(app)


def main() -> None:
    build_app()()


if __name__ == "__main__":
    main()
