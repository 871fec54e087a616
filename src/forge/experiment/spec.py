"""What an experiment is: a grid of method × variant × seed cells, each an ordinary ``forge evolve`` run.

An experiment is described once (flags or a YAML file) and stored in ``EXP/experiment.json``, so
``forge experiment resume EXP`` needs nothing else. Every cell's run configuration is built from the
same pieces, lowest precedence first:

1. the experiment's ``config`` YAML file (any ``forge evolve --config`` file),
2. its task, prior, designer, the cell's method and seed,
3. ``settings`` (``key=value``; ``LABEL:key=value`` applies to one method label only),
4. the cell's variant (a named list of ``key=value``; may also be ``LABEL:key=value``).

A method entry is a method name (``revolve-auto``) or ``LABEL=METHOD``
(``revolve-auto-10x=revolve-auto``), so one method can appear twice with different settings.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from forge.errors import ConfigError
from forge.evolution.methods import get_method

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
DEFAULT_VARIANT = "default"


@dataclass(frozen=True)
class Cell:
    """One run of the grid; ``path`` is relative to the experiment directory."""

    label: str
    method: str
    variant: str
    seed: int

    @property
    def path(self) -> str:
        return f"{self.label}/{self.variant}/seed-{self.seed}"


@dataclass(frozen=True)
class ExperimentSpec:
    task: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...] = (0, 1, 2)
    prior: str | None = None
    designer: str | None = None
    settings: tuple[str, ...] = ()
    variants: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: {DEFAULT_VARIANT: ()})
    config_file: str | None = None
    task_files: tuple[str, ...] = ()
    cell_workers: int = 1
    """More than 1: cells run as Ray tasks, this many at once (each cell's candidates run inside it)."""
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if not self.task:
            raise ConfigError("an experiment needs a task; pass --task NAME (see forge tasks)")
        if not self.methods:
            raise ConfigError("an experiment needs at least one method; pass --methods forge-island,revolve-auto,...")
        if not self.seeds:
            raise ConfigError("an experiment needs at least one seed; pass --seeds 0,1,2")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds repeat: {list(self.seeds)}")
        labels = [parse_method_entry(m)[0] for m in self.methods]
        if len(set(labels)) != len(labels):
            raise ConfigError(f"method labels repeat: {labels}; name a second copy LABEL=METHOD")
        if not self.variants:
            raise ConfigError("an experiment needs at least one variant (the default one has no settings)")
        for name in self.variants:
            _check_name(name, "variant")
        for item in (*self.settings, *(s for v in self.variants.values() for s in v)):
            label, _ = split_label(item)
            if label is not None and label not in labels:
                raise ConfigError(f"setting {item!r} names method label {label!r}, which is not one of {labels}")
        if self.cell_workers < 1:
            raise ConfigError(f"cell_workers must be at least 1, got {self.cell_workers}")

    # ---------------------------------------------------------------- the grid
    def cells(self) -> list[Cell]:
        """Every cell, method-major then variant then seed (the order they run in)."""
        out = []
        for entry in self.methods:
            label, method = parse_method_entry(entry)
            for variant in self.variants:
                for seed in self.seeds:
                    out.append(Cell(label, method, variant, int(seed)))
        return out

    def labels(self) -> list[str]:
        return [parse_method_entry(m)[0] for m in self.methods]

    def overrides_for(self, cell: Cell) -> list[str]:
        """The ``--set`` items of one cell: experiment-wide ones, then its variant's (later wins)."""
        return [s for s in (*self.settings, *self.variants[cell.variant]) if _applies(s, cell.label)]

    def run_config(self, cell: Cell) -> Any:
        """The cell's RunConfig, exactly as ``forge evolve`` would build it from the same options."""
        from forge.evolution.settings import build_run_config

        return build_run_config(
            task=self.task, prior=self.prior, method=cell.method, designer=self.designer, seed=cell.seed,
            overrides=[split_label(s)[1] for s in self.overrides_for(cell)], config_file=self.config_file,
            task_files=list(self.task_files),
        )

    def check(self) -> dict[str, Any]:
        """Build every cell's configuration now, so a typo fails before the first cell runs; return them
        by cell path."""
        configs = {}
        for cell in self.cells():
            try:
                config = self.run_config(cell)
            except ConfigError as exc:
                raise ConfigError(f"cell {cell.path}: {exc}") from None
            if self.cell_workers > 1 and config.executor.kind == "ray":
                # a cell task holds a Ray CPU; its candidates, as Ray tasks too, could wait for ever
                raise ConfigError(
                    f"cell {cell.path} trains its candidates on Ray, and --cell-workers {self.cell_workers} runs cells "
                    "as Ray tasks: use one or the other (cells in parallel with serial candidates inside, or one "
                    "cell at a time with executor.kind=ray)")
            configs[cell.path] = config
        self._preflight(configs)
        return configs

    def _preflight(self, configs: Mapping[str, Any]) -> None:
        """What each cell's run would check at its start (the prior and its body, the trainer, the
        reward files), done for every cell before the first one runs; cells that share those parts
        are checked once."""
        from forge.errors import ForgeError
        from forge.evolution.preflight import preflight
        from forge.tasks import get_task, load_task_file

        for f in self.task_files:
            load_task_file(f)
        seen: set[tuple[Any, ...]] = set()
        for path, config in configs.items():
            key = (config.task, tuple(sorted(config.task_options.items())), config.method.uses_prior and config.prior,
                   config.trainer, config.designer, config.reward_files)
            if key in seen:
                continue
            seen.add(key)
            try:
                preflight(config, get_task(config.task, **dict(config.task_options)))
            except ForgeError as exc:
                raise ConfigError(f"cell {path}: {exc}") from None

    # ---------------------------------------------------------------- storage
    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["methods"], d["seeds"], d["settings"], d["task_files"] = (
            list(self.methods), list(self.seeds), list(self.settings), list(self.task_files))
        d["variants"] = {k: list(v) for k, v in self.variants.items()}
        return d

    def same_grid(self, other: "ExperimentSpec") -> bool:
        """Whether ``other`` computes the same cells (where cells run may differ)."""
        strip = lambda d: {k: v for k, v in d.items() if k not in ("cell_workers", "ray_address")}  # noqa: E731
        return strip(self.to_dict()) == strip(other.to_dict())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ExperimentSpec":
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown experiment keys {unknown}; known: {sorted(known)}")
        for key in ("methods", "settings", "task_files"):
            if key in data:
                data[key] = _as_items(data[key], key)
        if "seeds" in data:
            data["seeds"] = tuple(parse_seeds(data["seeds"]))
        if "variants" in data:
            raw = data["variants"] or {}
            if not isinstance(raw, Mapping):
                raise ConfigError("variants must map a name to a list of key=value settings")
            data["variants"] = {str(k): _as_items(v or (), f"variants.{k}") for k, v in raw.items()}
        for key in ("prior", "config_file"):
            if data.get(key):
                data[key] = str(Path(data[key]).resolve())
        try:
            return cls(**data)
        except TypeError as exc:
            raise ConfigError(f"invalid experiment: {exc}") from None

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> "ExperimentSpec":
        from forge.evolution.settings import read_yaml_mapping

        data = read_yaml_mapping(path, "experiment file", "task, methods, seeds, settings, variants")
        file_methods, wanted = data.get("methods"), overrides.get("methods")
        data.update({k: v for k, v in overrides.items() if v is not None})
        if wanted is not None and file_methods:
            data = select_methods(data, _as_items(file_methods, "methods"), _as_items(wanted, "methods"))
        return cls.from_dict(data)


def select_methods(data: Mapping[str, Any], file_methods: Sequence[str], wanted: Sequence[str]) -> dict[str, Any]:
    """A spec file's grid cut down to the ``--methods`` given with it.

    A bare label of the file's (``human``) picks its entry (``human=revolve-auto``), and the settings
    the file scopes to labels left out (``revolve-10x:budget=50000``) go with them, so one spec file
    can be run a few methods at a time. A setting naming a label the file does not have either stays
    an error (a typo)."""
    entries = {parse_method_entry(m)[0]: m for m in file_methods}
    picked = tuple(entries.get(m.strip(), m) for m in wanted)
    kept = {parse_method_entry(m)[0] for m in picked}
    dropped = set(entries) - kept

    def keep(item: str) -> bool:
        return split_label(item)[0] not in dropped

    out = dict(data)
    out["methods"] = picked
    if "settings" in out:
        out["settings"] = tuple(i for i in _as_items(out["settings"], "settings") if keep(i))
    if isinstance(out.get("variants"), Mapping):
        out["variants"] = {k: tuple(i for i in _as_items(v or (), f"variants.{k}") if keep(i))
                           for k, v in out["variants"].items()}
    return out


def parse_method_entry(entry: str) -> tuple[str, str]:
    """``"revolve-auto"`` -> (revolve-auto, revolve-auto); ``"r10=revolve-auto"`` -> (r10, revolve-auto)."""
    label, _, method = entry.partition("=")
    label, method = label.strip(), (method or label).strip()
    _check_name(label, "method label")
    get_method(method)
    return label, method


def split_label(item: str) -> tuple[str | None, str]:
    """``"revolve-auto:budget=50000"`` -> ("revolve-auto", "budget=50000"); no label -> (None, item)."""
    head, eq, _ = item.partition("=")
    if ":" in head and eq:
        label, _, rest = item.partition(":")
        return label.strip(), rest.strip()
    return None, item


def _applies(item: str, label: str) -> bool:
    owner, _ = split_label(item)
    return owner is None or owner == label


def parse_seeds(value: Any) -> list[int]:
    """``"0,1,2"``, ``"0-4"``, ``[0, 1]`` or ``3`` (one seed) to a list of ints."""
    if isinstance(value, int):
        return [value]
    items = value if isinstance(value, (list, tuple)) else str(value).split(",")
    seeds: list[int] = []
    for item in items:
        text = str(item).strip()
        try:
            if re.fullmatch(r"\d+-\d+", text):
                lo, hi = (int(x) for x in text.split("-"))
                seeds.extend(range(lo, hi + 1))
            elif text:
                seeds.append(int(text))
        except ValueError:
            raise ConfigError(f"seeds must be integers or ranges like 0-4, got {text!r}") from None
    return seeds


def parse_variants(items: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """``--variant NAME:key=value`` items (repeatable; one name may collect several settings)."""
    out: dict[str, list[str]] = {}
    for item in items:
        name, sep, setting = item.partition(":")
        if not sep or "=" not in setting:
            raise ConfigError(f"--variant expects NAME:key=value (e.g. low-lr:adapt.lr=3e-4), got {item!r}")
        out.setdefault(name.strip(), []).append(setting.strip())
    return {k: tuple(v) for k, v in out.items()}


def _as_items(value: Any, what: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return tuple(s.strip() for s in value.split(",") if s.strip()) if what == "methods" else (value,)
    if isinstance(value, (list, tuple)):
        return tuple(str(v) for v in value)
    raise ConfigError(f"{what} must be a list, got {type(value).__name__}")


def _check_name(name: str, what: str) -> None:
    if not NAME.match(name):
        raise ConfigError(f"{what} {name!r} must be letters, digits, '.', '_' or '-' (it names a folder)")
