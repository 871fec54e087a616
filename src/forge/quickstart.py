"""``forge quickstart``: the whole FORGE loop on a laptop-sized task in a few minutes.

1. A small cheetah skill prior: the one shipped inside the package when present, else one made once
   with ``forge pretrain`` settings recorded below and cached in the user cache directory.
2. Three generations of FORGE (island) on ``cheetah-run`` with the offline mutation designer (or the
   LLM when ``FORGE_LLM_BASE_URL`` is set), each child inheriting its parent's policy.
3. A report (fitness per generation, lineage, winning reward sequence) in the run directory.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from rich.console import Console

PRIOR_NAME = "cheetah-quickstart-v2"


@dataclass(frozen=True)
class QuickstartSettings:
    """Sized so the whole run fits in under 10 minutes on two cores (see benchmarks/RESULTS.md)."""

    task: str = "cheetah-run"
    embodiment: str = "cheetah"
    explore_steps: int = 30_000
    train_steps: int = 10_000
    generations: int = 3
    population: int = 4
    islands: int = 2
    capacity: int = 4
    budget: int = 5_000
    eval_episodes: int = 2
    executor: str = "ray"  # two candidates at once on two cores (one torch thread each)
    seed: int = 0  # the run's seed (proposals, island draws, fine-tuning); `forge quickstart --seed N`
    prior_seed: int = 0  # the prior made when none is shipped; one prior serves every run seed

    def pretrain_command(self, out: str) -> str:
        return (
            f"forge pretrain --embodiment {self.embodiment} --preset cpu --explore-steps {self.explore_steps} "
            f"--train-steps {self.train_steps} --out {out}"
        )


def cache_root() -> Path:
    """Where FORGE caches priors: ``$FORGE_CACHE_DIR``, else ``$XDG_CACHE_HOME/forge``, else ``~/.cache/forge``."""
    if os.environ.get("FORGE_CACHE_DIR"):
        return Path(os.environ["FORGE_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "forge"


def packaged_prior() -> Path | None:
    path = Path(str(resources.files("forge") / "data" / "priors" / PRIOR_NAME))
    return path if (path / "manifest.json").is_file() else None


def ensure_prior(settings: QuickstartSettings, console: Console) -> Path:
    """The quickstart prior: shipped with the package, cached from an earlier run, or made now."""
    from forge.prior import PriorConfig, pretrain

    shipped = packaged_prior()
    if shipped is not None:
        console.print(f"prior: shipped with FORGE ({shipped})")
        return shipped
    cached = cache_root() / "priors" / PRIOR_NAME
    if (cached / "manifest.json").is_file():
        console.print(f"prior: cached at {cached}")
        return cached
    console.print(
        f"prior: none cached yet; pretraining one now (once), the same as\n  {settings.pretrain_command(str(cached))}"
    )
    config = PriorConfig.from_preset(
        "cpu", **{"explore.steps": settings.explore_steps}, train_steps=settings.train_steps, seed=settings.prior_seed
    )
    pretrain(settings.embodiment, config, cached, buffer_variant="rnd", progress=True)
    return cached


def quickstart_config(settings: QuickstartSettings, prior: str | Path) -> Any:
    """The quickstart's RunConfig, made as ``forge evolve`` makes one from the same options (the
    designer, the LLM's requests in flight and the executor decided in one place)."""
    from forge.evolution import build_run_config

    s = settings
    return build_run_config(
        task=s.task, prior=prior, method="forge-island", generations=s.generations, population=s.population,
        islands=s.islands, capacity=s.capacity, budget=s.budget, seed=s.seed, executor=s.executor,
        overrides=[f"adapt.eval_episodes={s.eval_episodes}"],
    )


def run_quickstart(out: str | Path | None = None, settings: QuickstartSettings | None = None, console: Console | None = None) -> dict[str, Any]:
    """Run the quickstart end to end and return a summary (also printed)."""
    from forge.evolution import run_evolution
    from forge.evolution.store import RunStore
    from forge.evolution.view import RichObserver
    from forge.report.html import build_report

    settings = settings or QuickstartSettings()
    console = console or Console(stderr=True)
    start = time.perf_counter()
    prior = ensure_prior(settings, console)
    run_dir = Path(out) if out else Path("runs") / f"quickstart-{time.strftime('%Y%m%d-%H%M%S')}"
    config = quickstart_config(settings, prior)
    store = RunStore(run_dir)
    observer = RichObserver(console, generations=settings.generations)
    try:
        if store.exists():
            from forge.evolution import resume_run

            console.print(f"continuing the quickstart run in {run_dir}")
            outcome = resume_run(run_dir, observer=observer)
        else:
            outcome = run_evolution(config, run_dir, observer=observer)
    finally:
        observer.stop()
    report = build_report(run_dir)
    best = [g.get("best") for g in store.read_generations()]
    summary = {
        "run_dir": str(run_dir),
        "report": str(report),
        "designer": config.designer,
        "best_fitness_per_generation": best,
        "best_fitness": outcome.best_fitness,
        "wall_time_s": time.perf_counter() - start,
    }
    return summary
