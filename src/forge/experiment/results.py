"""An experiment's numbers, read from its cells' run directories (nothing is kept anywhere else).

``collect`` gives one :class:`CellResult` per cell that has finished at least one generation; the
report and ``forge experiment status`` are built on it, the statistics on its arrays.
``collect_many`` pools the cells of several experiments of one task (a grid extended later by
another ``forge experiment``), refusing to pool runs that are not comparable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from forge.errors import ForgeError
from forge.experiment.store import ExperimentStore
from forge.experiment.spec import Cell, ExperimentSpec


@dataclass(frozen=True)
class CellResult:
    cell: Cell
    group: str
    """The name the cell's runs share in tables and statistics (see :func:`group_name`)."""
    experiment: Path
    """The experiment directory the cell belongs to."""
    status: str
    best_per_generation: tuple[float | None, ...]
    """The fittest individual of each generation (the paper's post-peak plots show this one)."""
    best_so_far: tuple[float | None, ...]
    """The cumulative best after each generation: what a search has found so far."""
    env_steps: tuple[int, ...]
    """Candidate env steps used up to the end of each generation."""
    costs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def final(self) -> float | None:
        return self.best_so_far[-1] if self.best_so_far else None

    @property
    def run_dir(self) -> Path:
        return self.experiment / self.cell.path

    @property
    def pretraining_env_steps(self) -> int:
        return int(self.costs.get("pretraining_env_steps", 0))


def read_cell(store: ExperimentStore, cell: Cell, spec: ExperimentSpec) -> CellResult | None:
    """The cell's per-generation numbers, or None when it has not finished a generation yet."""
    from forge.evolution.store import RunStore

    run = RunStore(store.cell_dir(cell))
    if not run.exists():
        return None
    generations = run.read_generations()
    if not generations:
        return None
    state = run.read_state()
    steps, total = [], 0
    for g in generations:
        for child in g.get("children", []):
            ident = child["id"]
            if run.has_result(ident):
                total += int(run.read_result(ident).get("env_steps", 0))
        steps.append(total)
    return CellResult(
        cell=cell,
        group=group_name(cell, spec),
        experiment=store.root,
        status=state.status,
        best_per_generation=tuple(_num(g.get("best")) for g in generations),
        best_so_far=tuple(_num(g.get("best_so_far")) for g in generations),
        env_steps=tuple(steps),
        costs=dict(state.costs),
    )


def collect(root: str | Path) -> tuple[ExperimentSpec, list[CellResult]]:
    store = ExperimentStore(root)
    spec = store.read_spec()
    results = [r for r in (read_cell(store, c, spec) for c in spec.cells()) if r is not None]
    return spec, results


def collect_many(roots: Sequence[str | Path]) -> tuple[list[tuple[Path, ExperimentSpec]], list[CellResult]]:
    """The cells of several experiments as one pool: ``[(root, spec), ...]`` and every result.

    Pooling is how a grid grows after the fact (more methods or more seeds in a second experiment
    directory). It is refused where the statistics would mix unlike things: experiments of other
    tasks, one (group, seed) in two places, or one group whose runs were configured differently
    apart from the seed and where candidates ran.
    """
    if not roots:
        raise ForgeError("no experiment directory given")
    specs, results = [], []
    for root in (Path(r).resolve() for r in roots):  # absolute, so pages name and link them wherever they go
        spec, rs = collect(root)
        specs.append((root, spec))
        results.extend(rs)
    tasks = sorted({spec.task for _, spec in specs})
    if len(tasks) > 1:
        raise ForgeError(f"these experiments are of different tasks ({', '.join(tasks)}); a report pools one task")
    if len(specs) > 1:  # one experiment's cells are built from one spec: nothing to check, no config to read
        _check_poolable(results)
    return specs, results


def _check_poolable(results: Sequence[CellResult]) -> None:
    from forge.evolution.assembly import comparable_config
    from forge.evolution.store import RunStore

    seen: dict[tuple[str, int], Path] = {}
    reference: dict[str, tuple[Path, dict[str, Any]]] = {}
    for r in results:
        key = (r.group, r.cell.seed)
        if key in seen:
            raise ForgeError(f"{r.group} seed {r.cell.seed} is in two of the experiments ({seen[key]} and {r.run_dir}); "
                             "pass only one of them, or rename the method in one (LABEL=METHOD)")
        seen[key] = r.run_dir
        config = comparable_config(RunStore(r.run_dir).read_config())
        config["evolution"] = {k: v for k, v in config.get("evolution", {}).items() if k != "seed"}
        if r.group not in reference:
            reference[r.group] = (r.run_dir, config)
            continue
        first_dir, first = reference[r.group]
        if config != first:
            differ = sorted(_differences(first, config))
            raise ForgeError(f"{r.group} is configured differently in {first_dir} and {r.run_dir} "
                             f"({', '.join(differ)}); its seeds cannot be pooled into one score")


def _differences(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Dotted names of the fields where two nested mappings differ."""
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, Mapping) and isinstance(y, Mapping):
            out.extend(_differences(x, y, f"{prefix}{key}."))
        elif x != y:
            out.append(f"{prefix}{key}")
    return out


def group_name(cell: Cell, spec: ExperimentSpec) -> str:
    """How a (method label, variant) pair is named in tables: the label alone when there is one variant."""
    return cell.label if len(spec.variants) == 1 else f"{cell.label}/{cell.variant}"


def final_scores(results: Sequence[CellResult]) -> dict[str, np.ndarray]:
    """Each group's final cumulative-best fitness, one entry per seed that has a value."""
    out: dict[str, list[float]] = {}
    for r in results:
        if r.final is not None:
            out.setdefault(r.group, []).append(float(r.final))
    return {k: np.asarray(v) for k, v in out.items()}


def generation_curves(results: Sequence[CellResult], key: str = "best_so_far") -> dict[str, np.ndarray]:
    """(seeds, generations) per group over the generations every seed of the group has finished.

    A missing value (a generation where every child failed) carries the previous one forward; before
    any success it is 0.0, so a method that fails is drawn at the bottom rather than left out.
    """
    rows: dict[str, list[list[float]]] = {}
    for r in results:
        values = getattr(r, key)
        rows.setdefault(r.group, []).append(_filled(values))
    out = {}
    for k, v in rows.items():
        n = min(len(x) for x in v)
        out[k] = np.asarray([x[:n] for x in v], dtype=float)
    return out


def step_curves(results: Sequence[CellResult], with_pretraining: bool = True) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Per group, each seed's (env steps, cumulative best) after each generation; x counts pretraining."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for r in results:
        offset = r.pretraining_env_steps if with_pretraining else 0
        x = np.asarray(r.env_steps, dtype=float) + offset
        out.setdefault(r.group, []).append((x, np.asarray(_filled(r.best_so_far))))
    return out


def cost_rows(results: Sequence[CellResult]) -> list[dict[str, Any]]:
    """Mean cost per run of each group: env steps (with pretraining), wall time, LLM tokens, failures."""
    groups: dict[str, list[CellResult]] = {}
    for r in results:
        groups.setdefault(r.group, []).append(r)
    rows = []
    for name, rs in groups.items():
        c = [r.costs for r in rs]
        mean = lambda key: float(np.mean([float(x.get(key, 0)) for x in c]))  # noqa: E731
        rows.append({
            "group": name,
            "runs": len(rs),
            "pretraining_env_steps": mean("pretraining_env_steps"),
            "candidate_env_steps": mean("candidate_env_steps"),
            "total_env_steps": mean("total_env_steps"),
            "wall_time_s": mean("wall_time_s"),
            "llm_tokens": float(np.mean([float((x.get("llm_tokens") or {}).get("total_tokens", 0)) for x in c])),
            "failed_candidates": mean("failed_candidates"),
        })
    return rows


def _num(x: Any) -> float | None:
    return None if x is None else float(x)


def _filled(values: tuple[float | None, ...]) -> list[float]:
    out, last = [], 0.0
    for v in values:
        last = last if v is None else float(v)
        out.append(last)
    return out
