"""Run configuration: frozen dataclasses, a YAML file, ``--set key=value`` overrides.

A run directory records the fully resolved configuration (``config.json`` and ``config.yaml``), so
``forge resume RUN`` needs nothing but the directory, and a reader can see every value that was used.
Precedence, lowest first: dataclass defaults < ``--config FILE.yaml`` < explicit CLI options < ``--set``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import yaml

from forge.errors import ConfigError
from forge.fields import check_field_types, parse_assignment, require, scalar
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
        object.__setattr__(self, "py_modules", tuple(str(m) for m in (self.py_modules or ())))
        for folder in self.py_modules:
            if not Path(folder).is_dir():
                raise ConfigError(f"executor.py_modules: {folder} is not a folder; list package folders to ship to Ray workers")

    def timeout_for(self, budget: int) -> float:
        return float(self.timeout_s) if self.timeout_s is not None else max(600.0, budget / 20.0)


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs; JSON-serialisable so it is stored in the run directory.

    ``adapt`` is the FORGE learner's resolved :class:`~forge.adapt.config.AdaptConfig` (the
    ``adapt_preset`` with the run's overrides) and ``llm`` an
    :class:`~forge.designers.llm_config.LLMConfig`; both accept a mapping of settings and are
    validated here, so a misspelt or invalid ``--set adapt.lrr=...`` fails before anything runs.
    ``llm`` is stored unresolved: a field left None comes from the ``FORGE_LLM_*`` environment of the
    machine that runs or resumes the run (an API key never enters a run directory).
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
    """The LLM designer's settings (base_url, model, temperature, ...); None fields: the environment."""
    task_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword options of the task's factory (e.g. a target speed)."""
    task_files: tuple[str, ...] = ()
    """``--task-file`` Python files that register user tasks; their text travels with each job."""
    adapt_preset: str = "cpu"
    """The ``AdaptConfig`` preset (cpu | paper) that ``adapt`` starts from."""
    adapt: AdaptConfig | None = None
    """The FORGE learner's settings; a mapping given here holds overrides of ``adapt_preset``."""
    trainer_options: Mapping[str, Any] = field(default_factory=dict)
    """Free-form settings of a custom ``trainer``. With such a trainer an ``adapt.KEY`` that
    ``AdaptConfig`` does not know is put here, so ``--set adapt.KEY=...`` reaches it either way."""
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
        object.__setattr__(self, "trainer_options", dict(self.trainer_options or {}))
        self._resolve_adapt()
        self._resolve_llm()

    def _resolve_adapt(self) -> None:
        from forge.adapt.config import AdaptConfig

        if isinstance(self.adapt, AdaptConfig):
            return
        settings = dict(self.adapt or {})
        known = {f.name for f in fields(AdaptConfig)}
        if self.trainer != DEFAULT_TRAINER:  # a custom trainer's own keys are its options
            extra = {k: settings.pop(k) for k in sorted(set(settings) - known)}
            object.__setattr__(self, "trainer_options", {**extra, **self.trainer_options})
        try:
            adapt = AdaptConfig.from_preset(self.adapt_preset, **settings)
        except TypeError as exc:
            raise ConfigError(f"invalid adapt settings {sorted(settings)}: {exc}") from None
        object.__setattr__(self, "adapt", adapt)

    def _resolve_llm(self) -> None:
        from forge.designers.llm_config import LLMConfig

        if isinstance(self.llm, LLMConfig):
            return
        settings = dict(self.llm or {})
        known = {f.name for f in fields(LLMConfig)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ConfigError(f"unknown llm setting(s) {unknown}; known: {sorted(known)}")
        object.__setattr__(self, "llm", LLMConfig(**settings))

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

        cap = self.llm.max_in_flight or os.environ.get(ENV_MAX_IN_FLIGHT) or self.evolution.population
        try:
            cap = int(cap)
        except ValueError:
            raise ConfigError(f"{ENV_MAX_IN_FLIGHT} must be a whole number, got {cap!r}") from None
        return max(1, min(cap, self.evolution.population))

    def llm_config(self, **defaults: Any) -> LLMConfig:
        """The resolved ``LLMConfig`` of this run: its own settings, then ``defaults`` (e.g. the run's
        cache folder) for the fields it leaves None, then the environment's ``FORGE_LLM_*`` values."""
        filled = {k: v for k, v in defaults.items() if getattr(self.llm, k) is None}
        return dataclasses.replace(self.llm, **filled).resolved()

    def trainer_settings(self) -> Any:
        """What the trainer receives: the ``AdaptConfig`` for the FORGE learner; for a custom trainer a
        dict of the preset's name, every adapt field and the ``trainer_options``."""
        if self.trainer == DEFAULT_TRAINER:
            return self.adapt
        return {"preset": self.adapt_preset, **self.adapt.to_dict(), **self.trainer_options}

    @property
    def method(self):
        return get_method(self.evolution.method)

    def to_dict(self) -> dict[str, Any]:
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RunConfig":
        d = dict(d)
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ConfigError(f"unknown configuration keys {sorted(unknown)}; see docs/evolution.md for the valid ones")
        evo = _build(EvolutionConfig, d.pop("evolution", {}) or {}, "evolution")
        exe = _build(ExecutorConfig, d.pop("executor", {}) or {}, "executor")
        for key in ("reward_files", "task_files"):
            if key in d:
                d[key] = tuple(str(x) for x in (d[key] or ()))
        if "task" not in d or not d["task"]:
            raise ConfigError("no task given; pass --task NAME (see forge tasks)")
        try:
            return cls(**d, evolution=evo, executor=exe)
        except TypeError as exc:
            raise ConfigError(f"invalid run configuration: {exc}") from None


def _build(cls: type, d: Mapping[str, Any], prefix: str) -> Any:
    names = {f.name: f for f in fields(cls)}
    unknown = set(d) - set(names)
    if unknown:
        raise ConfigError(f"unknown {prefix} keys {sorted(unknown)}; valid ones are {', '.join(names)}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid {prefix} configuration: {exc}") from None


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


_EVO_KEYS = {f.name for f in fields(EvolutionConfig)}
_EXE_KEYS = {f.name for f in fields(ExecutorConfig)}
_TOP_KEYS = {f.name for f in fields(RunConfig)}


def set_key(tree: dict[str, Any], key: str, value: Any) -> None:
    """Set ``key`` (dotted, or a bare name of an evolution/executor field) in a nested config dict."""
    parts = key.split(".")
    if len(parts) == 1:
        if parts[0] in _EVO_KEYS and parts[0] not in _TOP_KEYS:
            parts = ["evolution", parts[0]]
        elif parts[0] in _EXE_KEYS and parts[0] not in _TOP_KEYS:
            parts = ["executor", parts[0]]
    if parts[0] not in _TOP_KEYS:
        raise ConfigError(f"unknown setting {key!r}; valid top-level keys are {', '.join(sorted(_TOP_KEYS))}")
    node = tree
    for p in parts[:-1]:
        child = node.get(p)
        if not isinstance(child, dict):
            child = dict(child or {})
            node[p] = child
        node = child
    node[parts[-1]] = value


def parse_overrides(items: list[str] | tuple[str, ...]) -> list[tuple[str, Any]]:
    """``key=value`` strings to (key, value) (:func:`forge.fields.parse_assignment`)."""
    return [parse_assignment(item) for item in items]


def read_yaml_mapping(path: str | Path, what: str = "config file", holds: str = "settings") -> dict[str, Any]:
    """A YAML file that must hold a mapping; every way it can be wrong is one sentence naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} {path} does not exist; pass an existing YAML file")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} {path} is not valid YAML ({exc}); fix the syntax") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path} must hold a mapping of {holds}")
    return data


def load_config_file(path: str | Path) -> dict[str, Any]:
    data = read_yaml_mapping(path)
    tree: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict) and k in ("evolution", "executor", "adapt", "llm", "task_options", "trainer_options"):
            for k2, v2 in v.items():
                set_key(tree, f"{k}.{k2}", scalar(v2))
        else:
            set_key(tree, str(k), scalar(v))
    return tree


def resolve_config(
    base: Mapping[str, Any] | None = None,
    cli: Mapping[str, Any] | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> RunConfig:
    """Merge a config-file tree, explicit CLI values (dotted keys, None = not given) and ``--set`` items."""
    return RunConfig.from_dict(merged_settings(base, cli, overrides))


def merged_settings(
    base: Mapping[str, Any] | None = None,
    cli: Mapping[str, Any] | None = None,
    overrides: Sequence[str] = (),
) -> dict[str, Any]:
    """The settings tree of :func:`resolve_config` before it becomes a RunConfig: a copy of ``base``,
    then the CLI values given (not None), then the ``--set`` items."""
    tree: dict[str, Any] = _deep_copy(dict(base or {}))
    for key, value in (cli or {}).items():
        if value is not None:
            set_key(tree, key, value)
    for key, value in parse_overrides(list(overrides)):
        set_key(tree, key, value)
    return tree


def build_run_config(
    *,
    task: str | None,
    prior: str | Path | None = None,
    method: str | None = None,
    designer: str | None = None,
    reward_files: Sequence[str | Path] | None = None,
    generations: int | None = None,
    population: int | None = None,
    islands: int | None = None,
    capacity: int | None = None,
    budget: int | None = None,
    seed: int | None = None,
    executor: str | None = None,
    ray_address: str | None = None,
    gpus_per_candidate: float | None = None,
    overrides: Sequence[str] | None = None,
    config_file: str | Path | None = None,
    task_files: Sequence[str | Path] | None = None,
) -> RunConfig:
    """The one way a run's configuration is made from user-facing settings (None = not given): what
    ``forge evolve``, ``forge quickstart``, ``forge experiment`` and Python callers all go through, so
    the same settings give the same run whichever door they come in by.

    Precedence, lowest first: defaults < ``config_file`` < the named arguments < ``overrides``
    (``--set key=value`` items), merged by :func:`merged_settings`. Besides merging it decides:

    * the designer when none is named anywhere: ``scripted`` when reward files are given, else the
      LLM when ``FORGE_LLM_BASE_URL`` is set, else the offline ``mutate`` designer;
    * a Ray address alone means the Ray executor;
    * paths (prior, reward files, task files) are made absolute, so a stored run resumes from any
      working directory;

    and refuses options that contradict each other instead of silently dropping one: reward files
    with a designer other than ``scripted``, or a Ray address with ``executor=serial``.
    """
    cli: dict[str, Any] = {
        "task": task,
        "prior": str(Path(prior).resolve()) if prior else None,
        "evolution.method": method,
        "designer": designer,
        "reward_files": [str(Path(p).resolve()) for p in reward_files] if reward_files else None,
        "evolution.generations": generations,
        "evolution.population": population,
        "evolution.islands": islands,
        "evolution.capacity": capacity,
        "evolution.budget": budget,
        "evolution.seed": seed,
        "executor.kind": executor,
        "executor.ray_address": ray_address,
        "executor.gpus_per_candidate": gpus_per_candidate,
        "task_files": [str(Path(f).resolve()) for f in task_files] if task_files else None,
    }
    tree = merged_settings(load_config_file(config_file) if config_file else None, cli, overrides or ())
    if "designer" not in tree:
        from forge.designers.factory import default_designer

        tree["designer"] = "scripted" if tree.get("reward_files") else default_designer()
    exe = tree.get("executor") or {}
    if exe.get("ray_address") and "kind" not in exe:
        set_key(tree, "executor.kind", "ray")
    _refuse_contradictions(tree)
    return RunConfig.from_dict(tree)


def _refuse_contradictions(tree: Mapping[str, Any]) -> None:
    """Settings that each make sense alone but not together: one sentence naming both."""
    designer = tree.get("designer")
    if tree.get("reward_files") and designer != "scripted":
        raise ConfigError(
            f"reward files are read only by the scripted designer, and this run uses {designer!r}: drop "
            "--reward-file, or use --designer scripted to train exactly those rewards")
    exe = tree.get("executor") or {}
    if exe.get("ray_address") and exe.get("kind") == "serial":
        raise ConfigError(
            f"a Ray address ({exe['ray_address']}) was given with the serial executor: drop --ray-address, "
            "or use --executor ray to train candidates on that cluster")


def _deep_copy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d


def to_yaml(cfg: Mapping[str, Any]) -> str:
    return yaml.safe_dump(_plain(cfg), sort_keys=True, default_flow_style=False)
