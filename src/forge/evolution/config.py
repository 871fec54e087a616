"""Run configuration: frozen dataclasses, validated when made and never rewritten afterwards.

A run directory records the fully resolved configuration (``config.json`` and ``config.yaml``), so
``forge resume RUN`` needs nothing but the directory, and a reader can see every value that was used.
Settings from files and the command line are merged in :mod:`forge.evolution.settings`.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from forge.errors import ConfigError
from forge.fields import check_field_types, require
from forge.evolution.methods import DEFAULT_METHOD, get_method

from forge.execution.jobs import DEFAULT_TRAINER

if TYPE_CHECKING:  # imported when a config is built: the CLI's startup must not pay for torch
    from forge.adapt.config import AdaptConfig
    from forge.designers.llm_config import LLMConfig


@dataclass(frozen=True)
class EvolutionConfig:
    """The evolutionary search itself (the paper's defaults, docs/evolution.md; ``budget`` is env steps per individual).

    ``budget`` defaults to a CPU-sized 5000 steps; the paper used 500_000 (5M for revolve-auto).
    """

    generations: int = 7
    """Generations to run (the first one trains the task's starters or the designer's first rewards)."""
    population: int = 16
    """Children trained per generation."""
    islands: int = 4
    """Islands of the programs database (a method may fix its own number)."""
    capacity: int = 8
    """Members an island keeps; the least fit is evicted while an island holds more."""
    crossover_prob: float = 0.5
    """Chance that a child is a crossover of two parents instead of a mutation of one."""
    migration_prob: float = 0.3
    """Chance per generation of a migration: the weaker half of the islands keep only their best member
    and each receives a copy of a stronger island's best."""
    temperature: float = 1.0
    """Softmax temperature of island selection (by mean fitness) and of parent selection within one."""
    method: str = DEFAULT_METHOD
    """forge-island | forge-elite | revolve-auto | inherit-only | prior-only | no-fitness (docs/evolution.md)."""
    budget: int = 5_000
    """Env steps each individual trains for."""
    seed: int = 0
    """Seed of every draw the search makes (plans, designer seeds, training seeds)."""

    def __post_init__(self) -> None:
        check_field_types(self, "evolution.")
        get_method(self.method)
        for name in ("generations", "population", "islands", "capacity", "budget"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"evolution.{name} must be at least 1, got {getattr(self, name)}")
        for name in ("crossover_prob", "migration_prob"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise ConfigError(f"evolution.{name} must lie in [0, 1], got {getattr(self, name)}")
        if float(self.temperature) <= 0:
            raise ConfigError(f"evolution.temperature must be positive, got {self.temperature}")


@dataclass(frozen=True)
class ExecutorConfig:
    """How candidates run. ``timeout_s`` None means max(600 s, budget / 20 steps per second)."""

    kind: str = "serial"
    """serial (one worker process on this machine) or ray (a local or remote Ray cluster)."""
    ray_address: str | None = None
    """Address of a running Ray cluster; None starts a local one."""
    cpus_per_candidate: float = 1.0
    """Cores a candidate holds while it trains."""
    gpus_per_candidate: float = 0.0
    """GPUs (or a fraction of one) a candidate holds on Ray."""
    timeout_s: float | None = None
    """Seconds a candidate may train; None: max(600 s, budget / 20 steps per second)."""
    torch_threads: int | None = None
    """Torch threads of a candidate; None: ``cpus_per_candidate`` (the cores it holds, serial or ray)."""
    device: str | None = None
    """Where candidates train (cpu, cuda, cuda:N); None: cuda when available, else cpu."""
    fresh_process: bool = False
    """serial: a new child process for every candidate (slower, isolates leaks)."""
    infra_retries: int = 2
    """ray: times a candidate is trained again after its worker or node was lost."""
    py_modules: tuple[str, ...] = ()
    """ray: local package folders shipped to every worker (Ray's runtime_env ``py_modules``), for the
    modules a --task-file or a custom trainer imports that the cluster's nodes do not have installed."""

    def __post_init__(self) -> None:
        check_field_types(self, "executor.")
        if self.timeout_s is not None:
            require(self.timeout_s > 0, "executor.timeout_s", "be positive (seconds a candidate may train)", self.timeout_s)
        if self.torch_threads is not None:
            require(self.torch_threads >= 1, "executor.torch_threads", "be at least 1", self.torch_threads)
        if self.kind not in ("serial", "ray"):
            raise ConfigError(f"unknown executor {self.kind!r}; choose serial or ray")
        if int(self.infra_retries) < 0:
            raise ConfigError(f"executor.infra_retries must be 0 or more, got {self.infra_retries}")
        if self.cpus_per_candidate <= 0 or self.gpus_per_candidate < 0:
            raise ConfigError("executor.cpus_per_candidate must be positive and gpus_per_candidate non-negative")
        if not isinstance(self.py_modules, tuple) or not all(isinstance(m, str) for m in self.py_modules):
            raise ConfigError(f"executor.py_modules must be a tuple of folder paths (str), got {self.py_modules!r}")
        for folder in self.py_modules:
            if not Path(folder).is_dir():
                raise ConfigError(f"executor.py_modules: {folder} is not a folder; list package folders to ship to Ray workers")

    def timeout_for(self, budget: int) -> float:
        return float(self.timeout_s) if self.timeout_s is not None else max(600.0, budget / 20.0)


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs; JSON-serialisable so it is stored in the run directory.

    ``adapt`` is the FORGE learner's :class:`~forge.adapt.config.AdaptConfig` (None: the
    ``adapt_preset``'s own values) and ``llm`` an :class:`~forge.designers.llm_config.LLMConfig`
    (None: every field from the environment). A config is never rewritten once made: settings given
    as mappings (a config file, ``--set adapt.lr=...``) become these types in :meth:`from_dict`,
    which :func:`build_run_config` goes through, so a misspelt or invalid ``--set adapt.lrr=...``
    fails before anything runs. ``llm`` is stored unresolved: a field left None comes from the
    ``FORGE_LLM_*`` environment of the machine that runs or resumes the run (an API key never enters
    a run directory).
    """

    task: str
    """Task name (``forge tasks``)."""
    prior: str | None = None
    """Skill prior directory (``forge pretrain``); needed by the methods that fine-tune one."""
    designer: str = "mutate"
    """llm | mutate | scripted | synthetic (tests and benchmarks)."""
    reward_files: tuple[str, ...] = ()
    """The scripted designer's reward files, handed out in order."""
    llm: LLMConfig | None = None
    """The LLM designer's settings (base_url, model, temperature, ...); None, or None fields: the environment."""
    task_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword options of the task's factory (e.g. a target speed)."""
    task_files: tuple[str, ...] = ()
    """``--task-file`` Python files that register user tasks; their text travels with each job."""
    adapt_preset: str = "cpu"
    """The ``AdaptConfig`` preset (cpu | paper) that ``adapt`` starts from."""
    adapt: AdaptConfig | None = None
    """The FORGE learner's settings; None: ``adapt_preset``'s (see :meth:`adapt_config`)."""
    adapt_from_prior: tuple[str, ...] = ()
    """The ``adapt`` fields whose values came from the prior's own fine-tuning settings
    (``PRIOR/finetune_settings.json``, :mod:`forge.adapt.body_settings`), recorded so a stored run says
    why it fine-tuned that way; filled by :func:`~forge.evolution.settings.build_run_config`."""
    trainer_options: Mapping[str, Any] = field(default_factory=dict)
    """Free-form settings of a custom ``trainer``. With such a trainer, :meth:`from_dict` puts here an
    ``adapt.KEY`` that ``AdaptConfig`` does not know, so ``--set adapt.KEY=...`` reaches it either way."""
    trainer: str = DEFAULT_TRAINER
    """"module:function" with ``train_candidate``'s signature (the FORGE learner by default)."""
    evolution: EvolutionConfig = field(default_factory=EvolutionConfig)
    """The search: generations, population, islands, budget, seed, method."""
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    """Where candidates train: serial or Ray, and with what resources."""
    propose_workers: int | None = None
    """Designer calls in flight at once within a generation; None: see :meth:`proposals_in_flight`."""

    def __post_init__(self) -> None:
        check_field_types(self)
        if self.designer not in ("llm", "mutate", "scripted", "synthetic"):
            raise ConfigError(f"unknown designer {self.designer!r}; choose llm, mutate or scripted")
        if self.propose_workers is not None:
            require(self.propose_workers >= 1, "propose_workers", "be at least 1", self.propose_workers)
        if self.designer == "scripted" and not self.reward_files:
            raise ConfigError("the scripted designer needs reward files; pass --reward-file FILE (repeatable)")
        if get_method(self.evolution.method).uses_prior and not self.prior and self.trainer == DEFAULT_TRAINER:
            raise ConfigError(
                f"method {self.evolution.method} fine-tunes a skill prior; pass --prior DIR "
                "(make one with forge pretrain)"
            )
        from forge.adapt.config import AdaptConfig
        from forge.designers.llm_config import LLMConfig

        _require_type(self.adapt, "adapt", AdaptConfig, "AdaptConfig.from_preset('cpu', lr=1e-4)")
        _require_type(self.llm, "llm", LLMConfig, "LLMConfig(model='m')")
        if not isinstance(self.trainer_options, Mapping):
            raise ConfigError(f"trainer_options must be a mapping of settings, got {self.trainer_options!r}")
        self.adapt_config()  # the preset exists

    def adapt_config(self) -> AdaptConfig:
        """The FORGE learner's settings: ``adapt``, or ``adapt_preset``'s when it is None."""
        if self.adapt is not None:
            return self.adapt
        from forge.adapt.config import AdaptConfig

        return AdaptConfig.from_preset(self.adapt_preset)

    def llm_settings(self) -> LLMConfig:
        """The LLM designer's settings as given (None fields still to come from the environment)."""
        if self.llm is not None:
            return self.llm
        from forge.designers.llm_config import LLMConfig

        return LLMConfig()

    def proposals_in_flight(self) -> int:
        """Designer calls a generation keeps in flight: ``propose_workers`` when set, else, for the LLM
        designer, one per child (capped by ``llm.max_in_flight`` or ``FORGE_LLM_MAX_IN_FLIGHT`` when
        either is set) so a generation waits for one reply's latency, not K; 1 for the offline designers,
        whose proposals cost microseconds. Read when the run (or its resume) starts, like the rest of
        ``llm``, so the cap is the running machine's."""
        if self.propose_workers is not None:
            return max(1, int(self.propose_workers))
        if self.designer != "llm":
            return 1
        from forge.designers.llm_config import ENV_MAX_IN_FLIGHT

        cap = self.llm_settings().max_in_flight or os.environ.get(ENV_MAX_IN_FLIGHT) or self.evolution.population
        try:
            cap = int(cap)
        except ValueError:
            raise ConfigError(f"{ENV_MAX_IN_FLIGHT} must be a whole number, got {cap!r}") from None
        return max(1, min(cap, self.evolution.population))

    def llm_config(self, **defaults: Any) -> LLMConfig:
        """The resolved ``LLMConfig`` of this run: its own settings, then ``defaults`` (e.g. the run's
        cache folder) for the fields it leaves None, then the environment's ``FORGE_LLM_*`` values."""
        llm = self.llm_settings()
        filled = {k: v for k, v in defaults.items() if getattr(llm, k) is None}
        return dataclasses.replace(llm, **filled).resolved()

    def trainer_settings(self) -> Any:
        """What the trainer receives (:func:`forge.execution.jobs.trainer_argument`): the ``AdaptConfig``
        for the FORGE learner; for a custom trainer a dict of the preset's name, every adapt field and
        the ``trainer_options``."""
        from forge.execution.jobs import trainer_argument

        return trainer_argument(self.trainer, self.adapt_config(), self.adapt_preset, self.trainer_options)

    def job_settings(self) -> dict[str, Any]:
        """The learner settings every :class:`~forge.execution.jobs.CandidateJob` of this run carries."""
        return {"adapt_config": self.adapt_config(), "adapt_preset": self.adapt_preset,
                "trainer_options": dict(self.trainer_options)}

    @property
    def method(self):
        return get_method(self.evolution.method)

    def to_dict(self) -> dict[str, Any]:
        """Every value the run uses, ``adapt`` and ``llm`` written out in full (None: their defaults)."""
        out = plain_data(dataclasses.asdict(self))
        out["adapt"] = plain_data(self.adapt_config().to_dict())
        out["llm"] = plain_data(dataclasses.asdict(self.llm_settings()))
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RunConfig":
        """A config from a settings tree (a stored ``config.json``, a config file merged with ``--set``):
        ``adapt`` and ``llm`` mappings become their typed configs (an ``adapt`` mapping holds overrides
        of ``adapt_preset``; with a custom trainer the keys ``AdaptConfig`` does not know go to
        ``trainer_options``), each unknown key a :class:`ConfigError` naming it."""
        d = dict(d)
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ConfigError(f"unknown configuration keys {sorted(unknown)}; see docs/evolution.md for the valid ones")
        evo = _build(EvolutionConfig, d.pop("evolution", {}) or {}, "evolution")
        exe_settings = dict(d.pop("executor", {}) or {})
        if "py_modules" in exe_settings:  # a YAML or JSON list, or one folder
            modules = exe_settings["py_modules"] or ()
            exe_settings["py_modules"] = tuple(str(m) for m in ([modules] if isinstance(modules, (str, Path)) else modules))
        exe = _build(ExecutorConfig, exe_settings, "executor")
        for key in ("reward_files", "task_files", "adapt_from_prior"):
            if key in d:
                d[key] = tuple(str(x) for x in (d[key] or ()))
        if "task" not in d or not d["task"]:
            raise ConfigError("no task given; pass --task NAME (see forge tasks)")
        d.update(_typed_learner_settings(d))
        try:
            return cls(**d, evolution=evo, executor=exe)
        except TypeError as exc:
            raise ConfigError(f"invalid run configuration: {exc}") from None


def _require_type(value: Any, name: str, kind: type, example: str) -> None:
    """``value`` is None or a ``kind``; a mapping gets the way to pass one."""
    if value is not None and not isinstance(value, kind):
        raise ConfigError(f"RunConfig.{name} must be None or of type {kind.__name__} (e.g. {example}), got "
                          f"{type(value).__name__}; settings as a mapping go through RunConfig.from_dict or "
                          f"build_run_config(overrides=[...])")


def _typed_learner_settings(d: Mapping[str, Any]) -> dict[str, Any]:
    """``adapt``, ``llm`` and ``trainer_options`` of a settings tree as :class:`RunConfig` takes them."""
    from forge.adapt.config import AdaptConfig
    from forge.designers.llm_config import LLMConfig

    out: dict[str, Any] = {}
    options = dict(d.get("trainer_options") or {})
    adapt = d.get("adapt")
    if adapt is None or isinstance(adapt, Mapping):
        settings = dict(adapt or {})
        if d.get("trainer", DEFAULT_TRAINER) != DEFAULT_TRAINER:  # a custom trainer's own keys are its options
            known = {f.name for f in fields(AdaptConfig)}
            options = {**{k: settings.pop(k) for k in sorted(set(settings) - known)}, **options}
        try:
            out["adapt"] = AdaptConfig.from_preset(str(d.get("adapt_preset", "cpu")), **settings)
        except TypeError as exc:
            raise ConfigError(f"invalid adapt settings {sorted(settings)}: {exc}") from None
    llm = d.get("llm")
    if llm is None or isinstance(llm, Mapping):
        settings = dict(llm or {})
        unknown = sorted(set(settings) - {f.name for f in fields(LLMConfig)})
        if unknown:
            raise ConfigError(f"unknown llm setting(s) {unknown}; known: {sorted(f.name for f in fields(LLMConfig))}")
        out["llm"] = LLMConfig(**settings)
    out["trainer_options"] = options
    return out


def _build(cls: type, d: Mapping[str, Any], prefix: str) -> Any:
    names = {f.name: f for f in fields(cls)}
    unknown = set(d) - set(names)
    if unknown:
        raise ConfigError(f"unknown {prefix} keys {sorted(unknown)}; valid ones are {', '.join(names)}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid {prefix} configuration: {exc}") from None


def plain_data(obj: Any) -> Any:
    """``obj`` as JSON/YAML data: mappings with string keys, lists for tuples, strings for paths."""
    if isinstance(obj, Mapping):
        return {str(k): plain_data(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain_data(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj
