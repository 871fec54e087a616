"""The one gate every proposed program passes: the reward package's extraction, validation and trial.

Designers never judge code themselves; they hand text to :mod:`forge.rewards` and keep what it
accepts. The import is lazy so that prompt rendering and the CLI's help work even in a build where
the reward package failed to import, and so tests can count calls.
"""

from __future__ import annotations

from typing import Callable

from forge.tasks.spec import TaskSpec

Checker = Callable[[str, TaskSpec], str]
"""``(raw text, task) -> accepted source``; raises ``forge.rewards.RewardError`` when rejected."""


def validate_only(text: str, task: TaskSpec) -> str:
    """Extract and statically validate, without running the program (cheap: no child process)."""
    from forge.rewards import extract_source, validate_source

    source = extract_source(text)
    validate_source(source, task)
    return source


def validate_and_trial(text: str, task: TaskSpec) -> str:
    """Extract, validate and trial-run on sampled real states in a child process (what a run needs)."""
    from forge.rewards import RewardProgram, extract_source

    source = extract_source(text)
    RewardProgram.from_source(source, task, trial=True)
    return source


def checker_for(trial: bool) -> Checker:
    return validate_and_trial if trial else validate_only


def reward_error_types() -> tuple[type[BaseException], ...]:
    """The exception types that mean "this program was rejected" (as opposed to a bug of ours)."""
    from forge.rewards import RewardError

    return (RewardError,)
