"""Everything a run can check before anything trains, so a setup error is one sentence and a non-zero
exit at the start instead of a failure recorded in every child.

A run (and every cell of an experiment) is checked for: the trainer it names can be imported, the
prior opens and is of the task's body, the FORGE learner's settings apply to the task (a keeper
setting that needs a probing keeper the task does not get), and each scripted reward file passes the
reward package's static validation. The task, the designer's endpoint and every setting's type and range are checked
when the config and the run's parts are made.
"""

from __future__ import annotations

from pathlib import Path

from forge.errors import ConfigError, ForgeError
from forge.evolution.config import RunConfig
from forge.execution.jobs import DEFAULT_TRAINER, resolve_callable
from forge.tasks.spec import TaskSpec


def preflight(config: RunConfig, task: TaskSpec) -> None:
    """Raise :class:`~forge.errors.ForgeError` (one sentence, naming the file or setting) for the first
    problem found."""
    if config.trainer != DEFAULT_TRAINER:
        resolve_callable(config.trainer)
    if config.method.uses_prior and config.prior:
        check_prior(config.prior, task.embodiment)
    if config.method.uses_prior:
        config.adapt_config().for_task(task)
    if config.designer == "scripted":
        check_reward_files(config.reward_files, task)


def check_prior(prior: str, embodiment: str) -> None:
    if not Path(prior).is_dir():
        raise ConfigError(f"prior {prior} does not exist; make one with forge pretrain or fix --prior")
    from forge.prior.artifact import open_prior

    open_prior(prior, embodiment)


def check_reward_files(files: tuple[str, ...], task: TaskSpec) -> None:
    """Each file must hold a reward program this task accepts (checked statically: no trial run)."""
    from forge.designers.checks import reward_error_types, validate_only

    for name in files:
        path = Path(name)
        if not path.is_file():
            raise ConfigError(f"reward file {path} does not exist; pass an existing .py file or a saved LLM reply")
        text = path.read_text(encoding="utf-8", errors="replace")
        if not text.strip():
            raise ConfigError(f"reward file {path} is empty; write a compute_reward function in it")
        try:
            validate_only(text, task)
        except reward_error_types() as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"reward file {path} is not a usable reward for {task.name}: {first}") from None
        except ForgeError as exc:
            raise ConfigError(f"reward file {path}: {exc}") from None
