"""Executors: where candidates train. ``serial`` (default) runs them one by one in a child process;
``ray`` runs them as Ray tasks on a local machine or a cluster. Either way only the driver writes."""

from __future__ import annotations

from typing import Any, Callable

from forge.execution.base import EventCallback, Executor, Jobs, JobStream, ResultCallback, as_stream
from forge.execution.jobs import DEFAULT_TRAINER, CandidateJob, Trainer, payload_to_result, result_to_payload, run_job
from forge.execution.serial import SerialExecutor


def make_executor(
    kind: str = "serial",
    *,
    trainer: "str | Trainer" = DEFAULT_TRAINER,
    prior_dir: str | None = None,
    timeout_s: float | None = None,
    torch_threads: int | None = None,
    device: str | None = None,
    ray_address: str | None = None,
    cpus_per_candidate: float = 1.0,
    gpus_per_candidate: float = 0.0,
    fresh_process: bool = False,
    prior_loader: Callable[[str, str], Any] | None = None,
    infra_retries: int = 2,
    py_modules: tuple[str, ...] = (),
) -> Executor:
    """Build an executor by name; the Ray one is imported only when asked for."""
    from forge.errors import ConfigError

    if kind == "serial":
        threads = torch_threads if torch_threads is not None else max(1, int(round(cpus_per_candidate)))
        return SerialExecutor(trainer, prior_dir, timeout_s=timeout_s, torch_threads=threads, device=device,
                              fresh_process=fresh_process, prior_loader=prior_loader)
    if kind == "ray":
        from forge.execution.ray_executor import RayExecutor

        return RayExecutor(trainer, prior_dir, address=ray_address, num_cpus=cpus_per_candidate,
                           num_gpus=gpus_per_candidate, timeout_s=timeout_s, torch_threads=torch_threads,
                           prior_loader=prior_loader, infra_retries=infra_retries,
                           py_modules=py_modules)
    raise ConfigError(f"unknown executor {kind!r}; choose serial or ray")


__all__ = [
    "DEFAULT_TRAINER",
    "CandidateJob",
    "EventCallback",
    "Executor",
    "JobStream",
    "Jobs",
    "ResultCallback",
    "SerialExecutor",
    "Trainer",
    "as_stream",
    "make_executor",
    "payload_to_result",
    "result_to_payload",
    "run_job",
]
