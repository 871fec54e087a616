"""What an executor runs and what it sends back, plus the code a worker runs for one candidate.

A :class:`CandidateJob` holds only plain data (names, source text, checkpoint bytes), never a path
into the run directory: workers may live on other machines, and only the driver writes the run.
A worker returns a payload dict (the :class:`~forge.adapt.candidate.CandidateResult` fields, with the
checkpoint as bytes) that crosses a pipe or Ray's object store unchanged.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import random
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

from forge.adapt.candidate import CandidateResult
from forge.adapt.config import AdaptConfig
from forge.adapt.checkpoint import Checkpoint
from forge.errors import ConfigError
from forge.io import atomic_write_text
from forge.software import software

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

DEFAULT_TRAINER = "forge.adapt:train_candidate"

Trainer = Callable[..., CandidateResult]
"""``train_candidate(task, reward_source, init, budget, config, *, learner, prior, seed, progress)``."""


@dataclass(frozen=True)
class CandidateJob:
    id: str
    task: str
    reward_source: str
    budget: int
    learner: str
    seed: int
    adapt_config: AdaptConfig
    init: bytes | None = None  # Checkpoint.to_bytes() of the inherited policy
    uses_prior: bool = True
    task_options: Mapping[str, Any] = field(default_factory=dict)
    task_files: tuple[tuple[str, str], ...] = ()  # (path on the driver, its text): see task_file_payload
    trainer_options: Mapping[str, Any] = field(default_factory=dict)  # a custom trainer's own settings
    adapt_preset: str = "cpu"  # the preset adapt_config was made from (a custom trainer is told)


def trainer_argument(trainer: str | Callable[..., Any], adapt: AdaptConfig, preset: str,
                     options: Mapping[str, Any]) -> AdaptConfig | dict[str, Any]:
    """The settings a trainer is called with: the ``AdaptConfig`` itself for the FORGE learner; for a
    custom trainer one plain dict of the preset's name, every adapt field and its own options (so a
    trainer written without FORGE's classes reads ``config["lr"]`` and ``config["my_option"]`` alike)."""
    if trainer == DEFAULT_TRAINER or (callable(trainer) and _is_default(trainer)):
        return adapt
    return {"preset": preset, **adapt.to_dict(), **dict(options)}


def _is_default(fn: Callable[..., Any]) -> bool:
    from forge.adapt import train_candidate

    return fn is train_candidate


def task_file_payload(paths: Sequence[str | Path]) -> tuple[tuple[str, str], ...]:
    """``--task-file`` files as (path, text) for a job. A worker on another machine has no copy of the
    driver's files, so the job carries their text and the worker loads that (see ``_ensure_task_files``)."""
    out = []
    for path in paths:
        p = Path(path)
        try:
            out.append((str(p), p.read_text(encoding="utf-8")))
        except OSError as exc:
            raise ConfigError(f"task file {p} cannot be read ({exc}); pass an existing .py file") from None
    return tuple(out)


MOVED_TRAINERS = {"forge.execution.synthetic:train": "forge.testing.synthetic:train"}
"""Trainer names that earlier versions stored in run configs, and where they live now."""


def resolve_callable(spec: str | Callable[..., Any]) -> Callable[..., Any]:
    """A callable itself, or one named ``"package.module:attribute"`` (a moved one found where it went)."""
    if callable(spec):
        return spec
    spec = MOVED_TRAINERS.get(str(spec), spec)
    module, _, attr = str(spec).partition(":")
    if not module or not attr:
        raise ConfigError(f"trainer {spec!r} must look like 'package.module:function'")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"cannot import trainer {spec!r} ({exc}); check the trainer setting") from None




def load_prior(prior_dir: str, device: str) -> Any:
    """The skill prior; imported lazily so the loop and the test trainers run without ``forge.prior``."""
    from forge.prior import SkillPrior  # type: ignore[import-not-found]

    return SkillPrior.load(prior_dir, device)


def set_threads(n: int | None) -> None:
    """Match torch's intra-op threads to the cores this worker holds; oversubscribing 2 cores halves speed."""
    if n is None:
        return
    n = max(1, int(n))
    os.environ["OMP_NUM_THREADS"] = str(n)
    try:
        import torch

        torch.set_num_threads(n)
    except ImportError:  # pragma: no cover
        pass


def seed_everything(seed: int) -> None:
    """Seed the global RNGs too, so a learner that forgets to seed its own still repeats in a worker."""
    import numpy as np

    random.seed(seed)
    np.random.seed(seed % (2**32))
    try:
        import torch

        torch.manual_seed(seed)
    except ImportError:  # pragma: no cover
        pass


def _ensure_task_files(files: Sequence[tuple[str, str]]) -> None:
    """Import the job's task files: from the driver's path when this machine holds the same text there
    (a shared file system, or the driver's own machine), else from a copy of the text written under
    the temp directory, keyed by its digest. ``load_task_file`` imports each file once per process."""
    from forge.tasks import load_task_file

    for path, text in files:
        local = Path(path)
        try:
            same = local.is_file() and local.read_text(encoding="utf-8") == text
        except OSError:
            same = False
        if not same:
            digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
            local = Path(tempfile.gettempdir()) / "forge-task-files" / digest[:16] / Path(path).name
            local.parent.mkdir(parents=True, exist_ok=True)
            if not local.is_file():
                atomic_write_text(local, text)
        load_task_file(local)
    for path in (p for p in os.environ.get("FORGE_TASK_FILES", "").split(os.pathsep) if p):
        load_task_file(path)


def run_job(
    job: CandidateJob,
    trainer: str | Trainer,
    prior: "SkillPrior",
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Train one candidate in this process and return its payload; any exception becomes a failure.

    Exceptions are caught here (not in the driver) so the traceback the designer may see is the
    learner's own, and a candidate that raises costs nothing but itself. A trainer reports the env
    steps it has just taken (``progress(n)``, as ``train_candidate`` does); ``progress`` here is called
    with the steps taken so far, what an executor's events carry, so an executor that passes on only
    some of the calls (they throttle) still reports the right total.
    """
    start = time.perf_counter()
    if progress is not None:
        report, taken = progress, [0]

        def progress(steps: int) -> None:
            taken[0] += int(steps)
            report(taken[0])
    try:
        from forge.tasks import get_task

        _ensure_task_files(job.task_files)
        task = get_task(job.task, **dict(job.task_options))
        init = Checkpoint.from_bytes(job.init) if job.init is not None else None
        seed_everything(job.seed)
        fn = resolve_callable(trainer)
        settings = trainer_argument(trainer, job.adapt_config, job.adapt_preset, job.trainer_options)
        result = fn(
            task, job.reward_source, init, job.budget, settings,
            learner=job.learner, prior=prior if job.uses_prior else None, seed=job.seed, progress=progress,
        )
        if not isinstance(result, CandidateResult):
            raise TypeError(f"the trainer returned {type(result).__name__}, not a CandidateResult")
    except Exception as exc:  # noqa: BLE001 - a candidate's failure must never end the run
        tb = traceback.format_exc(limit=20)
        result = CandidateResult.failure(f"{type(exc).__name__}: {exc}\n{tb}", wall_time_s=time.perf_counter() - start)
    if not result.wall_time_s:
        result.wall_time_s = time.perf_counter() - start
    return result_to_payload(result)


def result_to_payload(result: CandidateResult) -> dict[str, Any]:
    return {
        "fitness": float(result.fitness),
        "checkpoint": result.checkpoint.to_bytes() if result.checkpoint is not None else None,
        "evaluation": dict(result.evaluation),
        "metrics": dict(result.metrics),
        "component_stats": result.component_stats,
        "env_steps": int(result.env_steps),
        "wall_time_s": float(result.wall_time_s),
        "error": result.error,
        "worker_pid": os.getpid(),
        "worker_software": software(),  # the process that trained it: on a cluster, not the driver's
    }


def payload_to_result(payload: Mapping[str, Any]) -> CandidateResult:
    ckpt = payload.get("checkpoint")
    fitness = float(payload.get("fitness", 0.0))
    error = payload.get("error")
    import math

    if error is None and not math.isfinite(fitness):
        error = f"the learner returned a non-finite fitness ({fitness})"
    if error is not None:
        fitness = 0.0
    metrics = dict(payload.get("metrics") or {})
    for key in ("worker_pid", "worker_node", "worker_software"):
        if key in payload:
            metrics.setdefault(key, payload[key])
    return CandidateResult(
        fitness=fitness,
        checkpoint=Checkpoint.from_bytes(ckpt) if ckpt is not None and error is None else None,
        evaluation=dict(payload.get("evaluation") or {}),
        metrics=metrics,
        component_stats=payload.get("component_stats") or {},
        env_steps=int(payload.get("env_steps", 0)),
        wall_time_s=float(payload.get("wall_time_s", 0.0)),
        error=error,
    )
