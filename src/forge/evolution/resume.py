"""Continue a killed or interrupted run from its directory alone.

Nothing is redone: individuals with ``result.json`` are finished, those with ``proposal.json`` keep
their reward (the designer is not asked again), and the LLM designer's cache in ``RUN/llm_cache``
answers any request it already paid for. Because every draw is derived from (seed, generation,
child), the resumed run takes exactly the decisions the uninterrupted one would have.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from forge.evolution.config import RunConfig
from forge.evolution.loop import LoopObserver, RunOutcome, run_evolution
from forge.evolution.store import RunDirError, RunStore


def load_run_config(run_dir: str | Path, executor_overrides: dict[str, Any] | None = None) -> RunConfig:
    """The configuration a run was started with (``config.json``, minus the resolved extras).

    ``executor_overrides`` (ExecutorConfig fields) change where its candidates run, never what they
    compute: resume and the studies over a run use it to move work onto Ray.
    """
    import dataclasses

    store = RunStore(run_dir)
    if not store.root.is_dir():
        raise RunDirError(f"run directory {store.root} does not exist; pass the --out folder of a forge evolve run")
    data = store.read_config()
    data.pop("resolved", None)
    config = RunConfig.from_dict(data)
    if executor_overrides:
        config = dataclasses.replace(config, executor=dataclasses.replace(config.executor, **executor_overrides))
    return config


def executor_overrides(executor: str | None, ray_address: str | None) -> dict[str, Any] | None:
    """The ``--executor`` / ``--ray-address`` options of a command that continues work on a run."""
    over: dict[str, Any] = {}
    if executor:
        over["kind"] = executor
    if ray_address:
        over.update(kind="ray", ray_address=ray_address)
    return over or None


def resume_run(
    run_dir: str | Path,
    *,
    designer: Any = None,
    executor: Any = None,
    observer: LoopObserver | None = None,
    trainer: Any = None,
    executor_overrides: dict[str, Any] | None = None,
    generations: int | None = None,
) -> RunOutcome:
    """Resume ``run_dir``. ``executor_overrides`` may change only where candidates run (e.g. serial -> ray),
    never what they compute. ``generations`` continues a run (finished or not) to that many generations
    in all; because every draw derives from (seed, generation, child), the extended run is the one that
    would have been run with that number from the start (the post-peak study runs this way)."""
    store = RunStore(run_dir)
    if generations is not None:
        extend_generations(store, generations)
    config = load_run_config(run_dir, executor_overrides)
    store.read_state()  # a clear error when the run never started
    return run_evolution(config, run_dir, designer=designer, executor=executor, observer=observer, trainer=trainer)


def extend_generations(store: RunStore, generations: int) -> None:
    """Raise the stored generation count so this and every later resume runs to ``generations``."""
    from forge.errors import ConfigError

    done = store.read_state().generation
    if generations < max(done, 1):
        raise ConfigError(f"{store.root} has already run {done} generations; --generations must be at least that")
    config = store.read_config()
    if int(config["evolution"]["generations"]) != generations:
        config["evolution"]["generations"] = int(generations)
        store.write_config(config)
