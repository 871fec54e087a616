"""Ray executor: each candidate is a Ray task with declared CPUs/GPUs; results come back to the driver.

The prior (with its buffer) is put in the object store once per executor, so workers on every node
read it from there instead of from a shared filesystem. A task returns the candidate's payload,
checkpoint bytes included, and the driver alone writes the run directory. Progress and start times
flow through a tiny actor, which is also how a hung candidate is noticed and cancelled.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from forge.adapt.candidate import CandidateResult
from forge.errors import ForgeError
from forge.execution.base import EventCallback, Jobs, ResultCallback, as_stream
from forge.execution.jobs import DEFAULT_TRAINER, CandidateJob, Trainer, load_prior, payload_to_result, run_job, set_threads
from forge.stopping import sigterm_kept

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

log = logging.getLogger(__name__)


class RayUnavailableError(ForgeError):
    """Ray cannot be imported or the cluster cannot be reached."""


def _import_ray() -> Any:
    try:
        import ray

        return ray
    except ImportError:
        raise RayUnavailableError("the ray executor needs Ray; install it with pip install 'ray[default]'") from None


def open_ray(address: str | None, **init_options: Any) -> tuple[Any, bool]:
    """The ``ray`` module, connected, and whether this call opened the connection (its caller then
    closes it with ``ray.shutdown``). A process already connected (a script that called ``ray.init``
    itself) keeps its connection. ``address`` None starts a local instance; an unreachable cluster
    is a :class:`RayUnavailableError` that says how to start one, not Ray's traceback. FORGE's SIGTERM
    handling survives ``ray.init``, which installs a handler that exits without saving the run."""
    ray = _import_ray()
    if ray.is_initialized():
        return ray, False
    _refuse_unreachable(address)
    try:
        with sigterm_kept():
            ray.init(address=address, include_dashboard=False, **init_options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RayUnavailableError(
            f"cannot connect to Ray at {address or 'a local instance'} ({exc}); start one with `ray start --head` "
            "or check --ray-address"
        ) from None
    return ray, True


def _refuse_unreachable(address: str | None, timeout_s: float = 5.0) -> None:
    """A ``host:port`` (or ``ray://host:port``) nobody listens on fails at once: ``ray.init`` itself
    retries such an address for over a minute before it gives up."""
    if not address or address == "auto" or address.startswith("local"):
        return
    hostport = address.split("://", 1)[-1].rsplit("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return  # not a form we can probe; Ray judges it
    import socket

    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            return
    except OSError as exc:
        raise RayUnavailableError(
            f"nothing answers at the Ray address {address} ({exc.strerror or exc}); start the cluster with "
            "`ray start --head` or check --ray-address") from None


def _task_body(job: CandidateJob, trainer: str | Trainer, prior: "SkillPrior", events: Any, threads: int | None) -> dict[str, Any]:
    """Runs inside a Ray worker: set threads from the resources this task holds, then train."""
    import ray

    held = ray.get_runtime_context().get_assigned_resources()
    set_threads(threads if threads is not None else max(1, int(round(held.get("CPU", 1)))))
    # the learner puts the prior on its own device (SFFineTuner calls prior.to), so nothing moves here
    # The start report is sent, never waited for: a task blocked in ray.get gives its CPU back to the
    # scheduler, which starts another candidate on it, so waiting here ran three candidates on two
    # cores. The driver's time limit counts from this report; a worker that dies before sending it
    # fails its task, which the driver sees without the report.
    try:
        events.report.remote("start", job.id, 0)
    except Exception:  # noqa: BLE001 - progress reports are best effort; losing them never fails a candidate
        pass
    last = [0.0]

    def progress(steps: int) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.5:
            last[0] = now
            try:
                events.report.remote("progress", job.id, int(steps))
            except Exception:  # noqa: BLE001
                pass

    payload = run_job(job, trainer, prior, progress)
    payload["worker_node"] = ray.get_runtime_context().get_node_id()  # where it ran, for the record
    return payload


def is_infrastructure_failure(exc: BaseException) -> bool:
    """A worker process that died, a node that left, an object the store lost: the machine failed, not
    the candidate. A reward that raises returns a failure payload instead, and a time-out is the
    driver's own decision, so neither ever reaches here as one of these."""
    import ray.exceptions as rex

    kinds = tuple(getattr(rex, name) for name in (
        "WorkerCrashedError", "NodeDiedError", "ObjectLostError", "OwnerDiedError", "LocalRayletDiedError",
        "ActorDiedError", "ObjectReconstructionFailedError") if hasattr(rex, name))
    return isinstance(exc, kinds) and not isinstance(exc, getattr(rex, "OutOfMemoryError", ()))


class _Events:
    """Collects (kind, id, steps) reports from tasks; the driver drains it while it waits."""

    def __init__(self) -> None:
        self._items: list[tuple[str, str, int]] = []

    def report(self, kind: str, ident: str, steps: int) -> None:
        self._items.append((kind, ident, steps))

    def drain(self) -> list[tuple[str, str, int]]:
        items, self._items = self._items, []
        return items


class RayExecutor:
    """Candidates as Ray tasks. Connects to ``address`` (``"auto"``, ``"ray://host:10001"``) or starts
    a local Ray with ``local_num_cpus`` when none is running."""

    name = "ray"

    def __init__(
        self,
        trainer: str | Trainer = DEFAULT_TRAINER,
        prior_dir: str | None = None,
        *,
        address: str | None = None,
        num_cpus: float = 1.0,
        num_gpus: float = 0.0,
        timeout_s: float | None = None,
        torch_threads: int | None = None,
        local_num_cpus: int | None = None,
        prior_loader: Callable[[str, str], Any] | None = None,
        max_retries: int = 0,
        infra_retries: int = 2,
        py_modules: tuple[str, ...] = (),
    ) -> None:
        self.trainer = trainer
        self.prior_dir = prior_dir
        self.num_cpus = float(num_cpus)
        self.num_gpus = float(num_gpus)
        self.timeout_s = timeout_s
        self.torch_threads = torch_threads
        self.prior_loader = prior_loader or load_prior
        self.max_retries = max_retries
        self.infra_retries = int(infra_retries)
        # local package folders Ray zips, uploads once and puts on every worker's path; Ray takes local
        # folders only for the whole job, so they go to the connection this executor opens
        runtime_env = {"py_modules": [str(Path(m).resolve()) for m in py_modules]} if py_modules else None
        if runtime_env is not None and _import_ray().is_initialized():
            raise RayUnavailableError(
                "executor.py_modules needs the executor to open the Ray connection, but Ray is already "
                "initialised in this process; pass runtime_env={'py_modules': [...]} to your own ray.init"
            )
        # worker stdout (MuJoCo notices, per-task prints) would break the live view; -v shows it
        options: dict[str, Any] = {"log_to_driver": logging.getLogger().isEnabledFor(logging.INFO)}
        if address is None and local_num_cpus is not None:
            options["num_cpus"] = local_num_cpus
        if runtime_env is not None:
            options["runtime_env"] = runtime_env
        self.ray, self._owns_ray = open_ray(address, **options)
        self._prior_ref: Any = None
        self._events: Any = None
        self._remote = self.ray.remote(_task_body)

    def _prior(self) -> Any:
        if self._prior_ref is None and self.prior_dir is not None:
            self._prior_ref = self.ray.put(self.prior_loader(self.prior_dir, "cpu"))
        return self._prior_ref

    def run(self, jobs: Jobs, on_result: ResultCallback, on_event: EventCallback | None = None) -> None:
        """Submit each job as soon as it is ready (Ray queues what the cluster cannot start yet) and
        call ``on_result`` in the driver as results arrive."""
        ray = self.ray
        if self._events is None:
            self._events = self._new_events()
        stream = as_stream(jobs)
        opts = {"num_cpus": self.num_cpus, "num_gpus": self.num_gpus, "max_retries": self.max_retries}
        pending: dict[Any, CandidateJob] = {}
        attempts: dict[str, int] = {}

        def submit(job: CandidateJob) -> None:
            attempts[job.id] = attempts.get(job.id, 0) + 1
            prior = self._prior() if job.uses_prior else None  # put in the object store once, on first use
            ref = self._remote.options(**opts).remote(job, self.trainer, prior, self._events, self.torch_threads)
            pending[ref] = job

        started: dict[str, float] = {}

        def drain() -> None:
            try:
                items = ray.get(self._events.drain.remote())
            except Exception as exc:  # noqa: BLE001 - the reports actor went with a node; progress is best effort
                log.warning("progress reports were lost (%s); starting a new collector", type(exc).__name__)
                self._events = self._new_events()
                return
            for kind, ident, steps in items:
                if kind == "start":
                    started.setdefault(ident, time.monotonic())
                if on_event:
                    on_event(kind, ident, steps)

        try:
            while pending or not stream.ended:
                if pending:
                    arrived = stream.ready()
                else:  # nothing running: wait for the next job rather than spin
                    job = stream.next(timeout=0.5)
                    arrived = [job] if job is not None else []
                for job in arrived:
                    submit(job)
                if not pending:
                    continue
                done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                drain()
                for ref in done:
                    job = pending.pop(ref)
                    result, lost = self._collect(ref, job, started, attempts[job.id])
                    if lost is not None and attempts[job.id] <= self.infra_retries:
                        # the machine failed, not the reward: train the same job again elsewhere
                        log.warning("candidate %s lost its worker (%s); retrying (attempt %d)", job.id, lost,
                                       attempts[job.id] + 1)
                        started.pop(job.id, None)
                        submit(job)
                        if on_event:
                            on_event("retry", job.id, 0)
                        continue
                    on_result(job, result)
                if self.timeout_s is not None:
                    now = time.monotonic()
                    for ref, job in list(pending.items()):
                        t0 = started.get(job.id)
                        if t0 is not None and now - t0 > self.timeout_s:
                            ray.cancel(ref, force=True)
                            pending.pop(ref)
                            on_result(job, CandidateResult.failure(
                                f"the candidate exceeded its wall-clock limit of {self.timeout_s:g} s and was cancelled",
                                wall_time_s=now - t0,
                            ))
            drain()  # progress reported after the last wait
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

    def _new_events(self) -> Any:
        """The progress collector, pinned to the driver's node so losing another node cannot take it."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = self.ray.get_runtime_context().get_node_id()
        return self.ray.remote(num_cpus=0)(_Events).options(
            scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=here, soft=True)).remote()

    def _collect(self, ref: Any, job: CandidateJob, started: dict[str, float], attempt: int) -> tuple[CandidateResult, str | None]:
        """The job's result, and the name of the infrastructure failure that lost it (None otherwise)."""
        lost = None
        try:
            result = payload_to_result(self.ray.get(ref))
        except Exception as exc:  # noqa: BLE001 - worker crash, OOM kill, node loss: that candidate fails
            t0 = started.get(job.id)
            lost = type(exc).__name__ if is_infrastructure_failure(exc) else None
            tried = f" after {attempt} attempts" if attempt > 1 else ""
            result = CandidateResult.failure(
                f"the candidate's Ray task failed{tried} ({type(exc).__name__}: "
                f"{str(exc).splitlines()[0] if str(exc) else ''})",
                wall_time_s=0.0 if t0 is None else time.monotonic() - t0,
            )
        result.attempts = attempt
        return result, lost

    def close(self) -> None:
        if self._events is not None:
            try:
                self.ray.kill(self._events)
            except Exception:  # noqa: BLE001
                pass
            self._events = None
        self._prior_ref = None
        if self._owns_ray and self.ray.is_initialized():
            self.ray.shutdown()
            self._owns_ray = False

    def __enter__(self) -> "RayExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
