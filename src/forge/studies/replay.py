"""Reward replay: is the *sequence* of evolved rewards what made the winner, or only its last reward?

The winning individual's policy was trained on a chain of rewards r_0 → r_1 → … → r_k (its policy
lineage), each for the run's budget B. A replay retrains from the start point (π0, or scratch for
SAC) with the total budget T = (k + 1)·B held fixed:

* ``forward``: the rewards in their evolved order, B each (a re-run of the curriculum on new seeds);
* ``shuffle``: the same rewards in a random order per seed, B each;
* ``skip``: only the final reward r_k, for all of T.

``indices`` picks a subsequence (e.g. 0, 3, 6) to replay instead of all of it; T is then split evenly
over the picked stages (forward and shuffle) and skip still trains r_k alone for T.
Results go to ``RUN/studies/replay/`` (one chain per mode and seed) with ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from forge.errors import ConfigError
from forge.evolution.resume import load_run_config
from forge.evolution.store import RunStore
from forge.studies.chains import Chain, Stage, run_chains, write_summary

MODES = ("forward", "shuffle", "skip")


def winning_sequence(run_dir: str | Path) -> list[tuple[str, str]]:
    """(id, reward source) of the winner's policy lineage, oldest first."""
    store = RunStore(run_dir)
    best = store.best()
    if best is None:
        raise ConfigError(f"{run_dir} has no successful individual to replay; let the run finish a generation")
    return [(ident, store.reward_source(ident)) for ident in store.policy_chain(best[0])]


def split_budget(total: int, parts: int) -> list[int]:
    """``total`` env steps over ``parts`` stages as evenly as integers allow (the remainder goes last)."""
    base = total // parts
    return [base] * (parts - 1) + [total - base * (parts - 1)]


def replay_chains(
    sequence: Sequence[tuple[str, str]], budget: int, modes: Sequence[str], seeds: Sequence[int], learner: str,
    indices: Sequence[int] | None = None,
) -> list[Chain]:
    """The chains of a replay study (pure: what to train, for how long, in which order)."""
    for mode in modes:
        if mode not in MODES:
            raise ConfigError(f"unknown replay mode {mode!r}; choose from {', '.join(MODES)}")
    total = budget * len(sequence)
    if indices is not None:
        bad = [i for i in indices if not 0 <= i < len(sequence)]
        if bad or not indices:
            raise ConfigError(f"--indices must pick stages 0..{len(sequence) - 1} of the winning sequence, got {list(indices)}")
        picked = [sequence[i] for i in indices]
    else:
        picked = list(sequence)
    tag = "" if indices is None else "-i" + "_".join(map(str, indices))
    chains = []
    for mode in modes:
        for seed in seeds:
            if mode == "skip":
                order = [sequence[-1]]
            elif mode == "shuffle":
                order = [picked[i] for i in np.random.default_rng(seed).permutation(len(picked))]
            else:
                order = picked
            budgets = split_budget(total, len(order)) if (mode == "skip" or indices is not None) else [budget] * len(order)
            stages = tuple(Stage(ident, src, b) for (ident, src), b in zip(order, budgets))
            chains.append(Chain(f"{mode}{tag}-seed-{seed}", int(seed), stages, learner,
                                {"mode": mode, "order": [s.reward_id for s in stages]}))
    return chains


def replay(
    run_dir: str | Path, modes: Sequence[str] = MODES, seeds: Sequence[int] = (0, 1, 2),
    indices: Sequence[int] | None = None, *, executor: Any = None,
    on_stage: Callable[..., None] | None = None, executor_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a replay study of ``run_dir``; return and store its summary."""
    import dataclasses

    config = load_run_config(run_dir)
    if executor_overrides:
        config = dataclasses.replace(config, executor=dataclasses.replace(config.executor, **executor_overrides))
    sequence = winning_sequence(run_dir)
    chains = replay_chains(sequence, config.evolution.budget, modes, seeds, config.method.learner, indices)
    root = Path(run_dir) / "studies" / "replay"
    results = run_chains(config, chains, root, executor=executor, on_stage=on_stage)
    return write_summary(root, results, "mode", {
        "winner": sequence[-1][0], "sequence": [i for i, _ in sequence],
        "budget_per_stage": config.evolution.budget, "total_env_steps": config.evolution.budget * len(sequence)})
