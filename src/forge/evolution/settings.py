"""Settings trees: a YAML file, command-line options and ``--set key=value`` items merged into one
mapping, and :func:`build_run_config`, the one way a :class:`~forge.evolution.config.RunConfig` is
made from user-facing settings.

Precedence, lowest first: dataclass defaults < ``--config FILE.yaml`` < explicit CLI options < ``--set``.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from forge.errors import ConfigError
from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig, plain_data
from forge.execution.jobs import DEFAULT_TRAINER
from forge.fields import parse_assignment, scalar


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
    * a prior that carries fine-tuning settings (``PRIOR/finetune_settings.json``, written by ``forge
      calibrate``) gives them to every ``adapt`` key the settings above leave unset, when the run uses
      the preset they were chosen for (``adapt_from_prior`` records which);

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
    from forge.adapt.body_settings import apply_body_settings

    from forge.evolution.methods import DEFAULT_METHOD, get_method

    method_name = str((tree.get("evolution") or {}).get("method", DEFAULT_METHOD))
    fine_tunes = tree.get("trainer") in (None, DEFAULT_TRAINER) and get_method(method_name).uses_prior
    # the prior's own fine-tuning settings, under everything the user set (a run that trains SAC has no use for them)
    filled = apply_body_settings(tree) if fine_tunes else []
    if filled:
        tree["adapt_from_prior"] = filled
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
    return yaml.safe_dump(plain_data(cfg), sort_keys=True, default_flow_style=False)
