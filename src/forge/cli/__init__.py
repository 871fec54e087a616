"""The ``forge`` command line, the top layer of the package. Thin: each command parses its options and
calls the library; nothing below this package imports it.

One module per group of commands (``forge.cli.evolution`` holds ``forge evolve`` and ``forge
resume``, ...); each defines ``register(app)``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape
from rich.table import Table

from forge.cli.console import console, guard, out

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="FORGE: evolve reward programs with an LLM while policies inherit and fine-tune a skill prior.",
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from forge.software import describe_source, software

        found = software()
        source = found.pop("source", None)
        line = "  ".join(f"{k} {v}" for k, v in found.items())
        print(line if source is None else f"{line}  (source {describe_source(source)})")
        raise typer.Exit()


@app.callback()
def _global(
    task_file: Optional[List[Path]] = typer.Option(
        None, "--task-file", help="Python file that registers your own task(s); may be repeated."
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print the versions of FORGE, torch, gymnasium, mujoco, ray, SB3 and Python, and "
                                      "FORGE's source commit when it runs from a git checkout, then exit."),
) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    files = list(task_file or []) + [Path(p) for p in os.environ.get("FORGE_TASK_FILES", "").split(os.pathsep) if p]
    if files:
        from forge.tasks import load_task_file

        for path in files:
            guard(lambda: load_task_file(path))


@app.command("tasks")
def tasks_command(as_json: bool = typer.Option(False, "--json", help="Print a JSON list instead of a table.")) -> None:
    """List every task: env id, dimensions, episode length, embodiment, whether the body can end an
    episode by falling, reward inputs, fitness."""
    from forge.tasks import list_tasks

    summaries = [t.summary() for t in list_tasks()]
    if as_json:
        out.print_json(json.dumps(summaries)) if sys.stdout.isatty() else print(json.dumps(summaries, indent=2))
        return
    # identifiers are never broken mid-word; the descriptions fold, beside the table when the
    # terminal is wide and under it, one paragraph per task, when it is not
    wide = out.width >= 120
    table = Table(title="FORGE tasks", show_lines=wide)
    for col in ("name", "env id", "obs/act/steps", "embodiment", "falls"):
        table.add_column(col, no_wrap=True)
    if wide:
        table.add_column("reward inputs", overflow="fold", ratio=1)
        table.add_column("fitness", overflow="fold", ratio=1)
    for s in summaries:
        ids = (s["name"], s["env_id"], f"{s['obs_dim']}/{s['act_dim']}/{s['max_steps']}", s["embodiment"],
               "yes" if s["ends_on_fall"] else "no")
        table.add_row(*ids, *((", ".join(s["reward_inputs"]), s["fitness"]) if wide else ()))
    out.print(table)
    if not wide:
        for s in summaries:
            out.print(f"[bold]{escape(s['name'])}[/]  reward inputs: {escape(', '.join(s['reward_inputs']))}\n"
                      f"  fitness: {escape(s['fitness'])}")


@app.command("quickstart")
def quickstart_command(
    run_dir: Optional[Path] = typer.Option(None, "--out", help="Run directory (default: runs/quickstart-<time>)."),
    seed: int = typer.Option(0, "--seed", help="Run seed: proposals, island draws and fine-tuning (the prior stays the same)."),
) -> None:
    """Evolve rewards for cheetah-run on a small shipped or cached prior: 3 generations, a few minutes."""

    def run() -> None:
        from forge.quickstart import QuickstartSettings, run_quickstart

        summary = run_quickstart(run_dir, settings=QuickstartSettings(seed=seed), console=console)
        best = summary["best_fitness_per_generation"]
        per_generation = ", ".join(f"gen {i}: {b:.3f}" if b is not None else f"gen {i}: -" for i, b in enumerate(best))
        console.print(f"best fitness (forward velocity, m/s) per generation: {per_generation}")
        console.print(f"finished in {summary['wall_time_s'] / 60:.1f} min with the {summary['designer']} designer")
        console.print(f"report: [bold]{summary['report']}[/]")

    guard(run)


COMMAND_MODULES: tuple[str, ...] = (
    "forge.cli.rewards",
    "forge.cli.designers",
    "forge.cli.prior",
    "forge.cli.adapt",
    "forge.cli.calibrate",
    "forge.cli.evolution",
    "forge.cli.experiment",
    "forge.cli.studies",
    "forge.cli.report",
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
    from forge.stopping import stop_on_sigterm

    stop_on_sigterm()  # a scheduler's SIGTERM saves and stops a run as Ctrl-C does
    build_app()()


if __name__ == "__main__":
    main()
