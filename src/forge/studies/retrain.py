"""Best-reward retraining: how good is the run's best reward on its own, given a longer budget?

The winner's final reward is trained once per budget and seed, from a clean start:

* ``init="prior"``: the FORGE learner from π0/ψ0 of a skill prior (the run's, or ``--prior``);
* ``init="scratch"``: SB3 SAC from scratch (the learner of the REvolve baselines).

Comparing the two at equal budgets separates what the reward is worth from what the prior adds;
comparing them with the run's own fitness shows what inheritance added. Results go to
``RUN/studies/retrain-best/`` (one chain per init, budget and seed) with ``summary.json``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Sequence

from forge.errors import ConfigError
from forge.evolution.resume import load_run_config
from forge.execution.jobs import DEFAULT_TRAINER
from forge.studies.chains import Chain, Stage, run_chains, write_summary
from forge.studies.replay import winning_sequence

INITS = {"prior": "forge-sf", "scratch": "sb3-sac"}  # learner names (forge.adapt.candidate; literals keep torch out of CLI startup)


def retrain_chains(best: tuple[str, str], budgets: Sequence[int], init: str, seeds: Sequence[int]) -> list[Chain]:
    if init not in INITS:
        raise ConfigError(f"--init must be prior or scratch, got {init!r}")
    if not budgets or any(int(b) < 1 for b in budgets):
        raise ConfigError(f"--budgets must be positive env-step counts, got {list(budgets)}")
    ident, source = best
    return [Chain(f"{init}-{int(b)}-seed-{s}", int(s), (Stage(ident, source, int(b)),), INITS[init],
                  {"init": init, "budget": int(b)})
            for b in budgets for s in seeds]


def retrain_best(
    run_dir: str | Path, budgets: Sequence[int], init: str = "prior", seeds: Sequence[int] = (0, 1, 2), *,
    prior: str | Path | None = None, executor: Any = None, on_stage: Callable[..., None] | None = None,
    executor_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    config = load_run_config(run_dir, executor_overrides)
    if prior is not None:
        config = dataclasses.replace(config, prior=str(Path(prior).resolve()))
    if init == "prior" and not config.prior and config.trainer == DEFAULT_TRAINER:
        raise ConfigError(f"{run_dir} was run without a skill prior; pass --prior DIR to retrain from π0")
    best = winning_sequence(run_dir)[-1]
    chains = retrain_chains(best, budgets, init, seeds)
    root = Path(run_dir) / "studies" / "retrain-best"
    results = run_chains(config, chains, root, executor=executor, on_stage=on_stage)
    return write_summary(root, results, "init-budget", {"reward": best[0], "prior": config.prior})
