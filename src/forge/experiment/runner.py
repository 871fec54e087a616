"""Run an experiment's cells, one after another or as Ray tasks, and resume a killed one cell by cell.

Each cell is an ordinary run directory (``EXP/<label>/<variant>/seed-N``) written by the evolution
loop, which already resumes a run without redoing finished individuals. So resuming an experiment is
only: skip the cells whose ``state.json`` says finished, continue the others. A cell that fails (a bad
prior, an unreachable LLM) is recorded in ``EXP/cells.json`` with its error and the others go on; the
experiment then ends with an error that lists it, and ``forge experiment resume EXP`` retries it.
"""

from __future__ import annotations

import traceback
from pathlib import Path
from typing import Any, Mapping

from forge.errors import ConfigError, ForgeError, Interrupted
from forge.experiment.spec import Cell, ExperimentSpec
from forge.experiment.store import CellState, ExperimentStore
from forge.stopping import stopped_by


class ExperimentIncomplete(ForgeError):
    """Some cells failed; the rest are finished and kept."""


def _resume_hint(store: ExperimentStore) -> str:
    return f"finished cells and individuals are kept; continue the experiment with: forge experiment resume {store.root}"


# ------------------------------------------------------------------------------------ one cell


def run_cell(spec: ExperimentSpec, cell: Cell, root: str | Path, *, observer: Any = None, trainer: Any = None) -> None:
    """Run or continue one cell's run directory (the loop skips whatever is already finished).

    The cell trains with the configuration the experiment recorded for it when the grid first ran
    (``EXP/configs.json``, see :func:`_store_configs`), and only where its candidates run comes from
    the experiment now. What the spec
    resolves to can change between start and resume without any option changing (a prior that gained
    ``finetune_settings.json`` from ``forge calibrate --write`` fills other ``adapt`` keys), and every
    cell of one experiment must train with the settings the experiment started with."""
    from forge.evolution.loop import run_evolution

    store = ExperimentStore(root)
    run_evolution(_cell_config(spec, cell, store), store.cell_dir(cell), observer=observer, trainer=trainer)


def _cell_config(spec: ExperimentSpec, cell: Cell, store: ExperimentStore) -> Any:
    import dataclasses

    from forge.evolution.config import RunConfig

    fresh = spec.run_config(cell)
    stored = store.configs().get(cell.path)
    if stored is None:  # run_experiment records every cell before any runs; only a bare call gets here
        return fresh
    config = RunConfig.from_dict({k: v for k, v in stored.items() if k != "resolved"})
    llm = config.llm  # a key given in the experiment's settings is never stored; it comes back from them
    if llm is not None and fresh.llm is not None and fresh.llm.api_key:
        llm = dataclasses.replace(llm, api_key=fresh.llm.api_key)
    return dataclasses.replace(config, executor=fresh.executor, llm=llm)


def _store_configs(spec: ExperimentSpec, store: ExperimentStore, configs: Mapping[str, Any]) -> None:
    """Record the configuration of every cell not recorded yet: the one a started cell's run directory
    holds, else the one resolved now (``configs``, from :meth:`ExperimentSpec.check`)."""
    from forge.evolution.assembly import resolved_config_dict
    from forge.evolution.store import RunStore

    known = store.configs()
    missing = [c for c in spec.cells() if c.path not in known]
    if not missing:
        return
    for cell in missing:
        run = RunStore(store.cell_dir(cell))
        known[cell.path] = run.read_config() if run.exists() else resolved_config_dict(configs[cell.path])
    store.write_configs(known)


def error_text(exc: Exception) -> str:
    """What ``cells.json`` records of a cell's failure: FORGE's own sentence, or the traceback of a crash."""
    return str(exc) if isinstance(exc, ForgeError) else traceback.format_exc(limit=8)


def _remote_cell(spec_dict: dict[str, Any], cell: Cell, root: str) -> str | None:
    """Body of a Ray cell task: None when the cell finished, else the error text."""
    try:
        run_cell(ExperimentSpec.from_dict(spec_dict), cell, root)
        return None
    except Exception as exc:  # noqa: BLE001 - a cell's crash is reported, never lost
        return error_text(exc)


# ------------------------------------------------------------------------------------ the grid


class ExperimentObserver:
    """Hooks of an experiment; the default does nothing."""

    def experiment_start(self, spec: ExperimentSpec, root: Path, todo: list[Cell]) -> None: ...
    def cell_start(self, cell: Cell, index: int, total: int) -> Any:
        """Return the loop observer for this cell's run (None: silent)."""
        return None
    def cell_end(self, state: CellState) -> None: ...
    def poll(self, states: list[CellState]) -> None:
        """Called about once a second while cells run as Ray tasks."""
    def experiment_end(self, states: list[CellState]) -> None: ...


def run_experiment(
    spec: ExperimentSpec,
    root: str | Path,
    *,
    observer: ExperimentObserver | None = None,
    trainer: Any = None,
) -> list[CellState]:
    """Run every unfinished cell of ``spec`` in ``root`` and return the final state of each cell.

    Starting an experiment in a directory that holds another grid is an error; the same grid (where
    cells run may differ) continues it.
    """
    store = ExperimentStore(root)
    observer = observer or ExperimentObserver()
    if store.exists():
        if not store.read_spec().same_grid(spec):
            raise ConfigError(
                f"{store.root} holds another experiment; continue it with `forge experiment resume {store.root}` "
                "or pick another --out")
    configs = spec.check()
    generations = {path: config.evolution.generations for path, config in configs.items()}
    store.write_spec(spec)
    _store_configs(spec, store, configs)
    cells = spec.cells()
    todo = [c for c in cells if store.state(c).status != "finished"]
    observer.experiment_start(spec, store.root, todo)
    errors = {k: v for k, v in store.errors().items() if k in {c.path for c in todo}}
    if spec.cell_workers > 1 and len(todo) > 1:
        _run_on_ray(spec, store, todo, errors, observer, generations)
    else:
        for n, cell in enumerate(todo):
            cell_observer = observer.cell_start(cell, n, len(todo))
            errors.pop(cell.path, None)
            store.write_errors(errors)
            try:
                run_cell(spec, cell, store.root, observer=cell_observer, trainer=trainer)
            except Interrupted as stop:  # Ctrl-C or SIGTERM: the cell saved its progress; the experiment stops
                raise Interrupted(f"{stop}\n{_resume_hint(store)}") from None
            except Exception as exc:  # noqa: BLE001 - a crash inside one cell (a lost Ray node, a bug) costs that cell only
                errors[cell.path] = error_text(exc)
                store.write_errors(errors)
            finally:
                if cell_observer is not None and hasattr(cell_observer, "stop"):
                    cell_observer.stop()
            observer.cell_end(store.state(cell, generations[cell.path]))
    states = [store.state(c, generations[c.path]) for c in cells]
    observer.experiment_end(states)
    failed = [s for s in states if s.status != "finished"]
    if failed:
        lines = "\n".join(f"  {s.cell.path}: {s.error or s.status}" for s in failed)
        raise ExperimentIncomplete(
            f"{len(failed)} of {len(states)} cells did not finish:\n{lines}\n"
            f"the others are kept; retry with: forge experiment resume {store.root}")
    return states


def resume_experiment(
    root: str | Path,
    *,
    cell_workers: int | None = None,
    ray_address: str | None = None,
    observer: ExperimentObserver | None = None,
    trainer: Any = None,
) -> list[CellState]:
    """Continue ``root`` from its stored spec; only where cells run (workers, Ray address) may change."""
    import dataclasses

    spec = ExperimentStore(root).read_spec()
    where = {k: v for k, v in (("cell_workers", cell_workers), ("ray_address", ray_address)) if v is not None}
    if where:
        spec = dataclasses.replace(spec, **where)
    return run_experiment(spec, root, observer=observer, trainer=trainer)


def _run_on_ray(
    spec: ExperimentSpec, store: ExperimentStore, todo: list[Cell], errors: dict[str, str],
    observer: ExperimentObserver, generations: Mapping[str, int],
) -> None:
    """Cells as Ray tasks, ``spec.cell_workers`` at once; each task runs its cell's whole loop."""
    from forge.execution.ray_executor import open_ray

    ray, owns = open_ray(spec.ray_address, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(_remote_cell)
    queue, running = list(todo), {}
    spec_dict = spec.to_dict()
    try:
        while queue or running:
            while queue and len(running) < spec.cell_workers:
                cell = queue.pop(0)
                errors.pop(cell.path, None)
                running[remote.remote(spec_dict, cell, str(store.root))] = cell
            store.write_errors(errors)
            ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = running.pop(ref)
                error = ray.get(ref)
                if error is not None:
                    errors[cell.path] = error
                    store.write_errors(errors)
                observer.cell_end(store.state(cell, generations[cell.path]))
            observer.poll([store.state(c, generations[c.path]) for c in running.values()])
    except KeyboardInterrupt as stop:  # the running cells are cancelled; each keeps its finished individuals
        raise Interrupted(f"stopped by {stopped_by(stop)}\n{_resume_hint(store)}") from None
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
        if owns:
            ray.shutdown()
