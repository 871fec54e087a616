"""Statistics across seeds, as the field reports them (Agarwal et al., 2021, via ``rliable``).

Pure functions of score arrays, so they are tested on hand-made matrices. A score matrix has one row
per run (seed) and one column per task; an experiment here has one task, so it is ``(n_seeds, 1)``.

* point estimates: interquartile mean (IQM: the mean of the middle 50 % of runs; with fewer than four
  runs nothing is trimmed and it equals the mean), mean, and the median over runs;
* 95 % stratified-bootstrap confidence intervals for each;
* performance profiles: the share of runs whose score exceeds each threshold τ;
* probability of improvement P(X > Y) between two methods, with its bootstrap interval.

The bootstrap is seeded, so a report is the same every time it is rendered.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

AGGREGATES = ("iqm", "mean", "median")


@dataclass(frozen=True)
class Estimate:
    value: float
    low: float
    high: float

    def to_dict(self) -> dict[str, float]:
        return {"value": self.value, "low": self.low, "high": self.high}


def _rliable():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from rliable import library, metrics
    return library, metrics


def _quiet(fn, *args, seed: int = 0, **kwargs):
    """Call rliable quietly and repeatably.

    rliable hands a RandomState to arch, which warns about it on every call, and parts of the
    bootstrap draw from NumPy's global generator; that one is seeded here and restored afterwards,
    so a report is the same every time and the caller's random stream is left alone.
    """
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn(*args, **kwargs)
    finally:
        np.random.set_state(saved)


def as_matrix(scores: Sequence[float] | np.ndarray) -> np.ndarray:
    """Per-seed scores to rliable's (runs, tasks) matrix; a 1-D list is one task."""
    arr = np.asarray(scores, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f"scores must be a non-empty (runs,) or (runs, tasks) array, got shape {arr.shape}")
    return arr


def aggregate_estimates(
    scores: Mapping[str, Sequence[float] | np.ndarray], *, reps: int = 2000, seed: int = 0
) -> dict[str, dict[str, Estimate]]:
    """IQM, mean and median of each method's runs, each with a 95 % stratified-bootstrap interval."""
    library, metrics = _rliable()
    # rliable's aggregate_median is the median over *tasks* of per-task means; with one task that is the
    # mean, so the median here is taken over every run's score instead
    funcs = (metrics.aggregate_iqm, metrics.aggregate_mean, lambda x: float(np.median(x)))
    matrices = {k: as_matrix(v) for k, v in scores.items()}
    points, intervals = _quiet(
        library.get_interval_estimates, matrices, lambda x: np.array([f(x) for f in funcs]),
        reps=reps, random_state=np.random.RandomState(seed), seed=seed)
    return {
        k: {name: Estimate(float(points[k][i]), float(intervals[k][0, i]), float(intervals[k][1, i]))
            for i, name in enumerate(AGGREGATES)}
        for k in matrices
    }


def curve_estimates(
    curves: Mapping[str, np.ndarray], *, reps: int = 1000, seed: int = 0
) -> dict[str, dict[str, np.ndarray]]:
    """IQM per point of a curve (e.g. best fitness per generation) with bootstrap bands.

    ``curves[k]`` is (runs, points). Returns ``{k: {"iqm": (points,), "low": ..., "high": ...}}``.
    """
    library, metrics = _rliable()
    data = {k: np.asarray(v, dtype=float)[:, None, :] for k, v in curves.items()}  # (runs, tasks=1, points)
    points, intervals = _quiet(
        library.get_interval_estimates, data,
        lambda x: np.array([metrics.aggregate_iqm(x[..., t]) for t in range(x.shape[-1])]),
        reps=reps, random_state=np.random.RandomState(seed), seed=seed)
    return {k: {"iqm": points[k], "low": intervals[k][0], "high": intervals[k][1]} for k in data}


def performance_profiles(
    scores: Mapping[str, Sequence[float] | np.ndarray], taus: Sequence[float] | np.ndarray, *, reps: int = 1000, seed: int = 0
) -> dict[str, dict[str, np.ndarray]]:
    """Fraction of runs with score > τ for each τ, with bootstrap bands: ``{k: {"profile", "low", "high"}}``."""
    library, _ = _rliable()
    matrices = {k: as_matrix(v) for k, v in scores.items()}
    profiles, cis = _quiet(library.create_performance_profile, matrices, np.asarray(taus, dtype=float), reps=reps, seed=seed)
    return {k: {"profile": np.asarray(profiles[k]), "low": np.asarray(cis[k][0]), "high": np.asarray(cis[k][1])}
            for k in matrices}


def probability_of_improvement(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, *, reps: int = 2000, seed: int = 0
) -> Estimate:
    """P(X > Y): the chance that a random run of X beats a random run of Y (ties count half)."""
    library, metrics = _rliable()
    pair = {"pair": [as_matrix(x), as_matrix(y)]}
    points, intervals = _quiet(
        library.get_interval_estimates, pair, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
        reps=reps, random_state=np.random.RandomState(seed), seed=seed)
    return Estimate(float(points["pair"][0]), float(intervals["pair"][0, 0]), float(intervals["pair"][1, 0]))


def profile_thresholds(scores: Mapping[str, Sequence[float] | np.ndarray], n: int = 41) -> np.ndarray:
    """Evenly spaced τ from just below the lowest score to the highest, for a readable profile plot."""
    values = np.concatenate([as_matrix(v).ravel() for v in scores.values()])
    lo, hi = float(values.min()), float(values.max())
    span = hi - lo or 1.0
    return np.linspace(lo - 0.05 * span, hi, n)
