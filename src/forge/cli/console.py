"""The command line's consoles and its error guard, shared by every module of ``forge.cli``.

``console`` writes progress and messages to stderr, ``out`` writes results to stdout (so a command's
output can be piped), and :func:`guard` turns FORGE's own errors into one sentence and an exit
status instead of a traceback.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import typer
from rich.console import Console

from forge.errors import ForgeError, Interrupted

console = Console(stderr=True)
out = Console()
T = TypeVar("T")


def guard(fn: Callable[[], T]) -> T:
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
