"""rliable aggregation on hand-made score matrices: known IQMs, probabilities of improvement, profiles."""

from __future__ import annotations

import numpy as np
import pytest

from forge.experiment import stats


def test_iqm_mean_median_of_known_scores():
    est = stats.aggregate_estimates({"a": [1, 2, 3, 4, 100, 5, 6, 7], "b": [1.0, 2.0, 4.0]}, reps=500)
    # a sorted: 1..7, 100; the middle half (drop two each end) is 3, 4, 5, 6
    assert est["a"]["iqm"].value == pytest.approx(4.5)
    assert est["a"]["mean"].value == pytest.approx(128 / 8)
    assert est["a"]["median"].value == pytest.approx(4.5)
    # three runs: nothing is trimmed, so the IQM is the mean
    assert est["b"]["iqm"].value == pytest.approx(7 / 3)
    for e in (*est["a"].values(), *est["b"].values()):
        assert e.low <= e.value <= e.high


def test_intervals_are_repeatable_and_tighten_with_more_runs():
    rng = np.random.default_rng(0)
    few, many = rng.normal(1.0, 1.0, 4), rng.normal(1.0, 1.0, 64)
    a = stats.aggregate_estimates({"few": few, "many": many}, reps=1000, seed=3)
    b = stats.aggregate_estimates({"few": few, "many": many}, reps=1000, seed=3)
    assert a == b
    width = lambda e: e["mean"].high - e["mean"].low  # noqa: E731
    assert width(a["many"]) < width(a["few"])


def test_probability_of_improvement_by_hand():
    # 16 pairs: 1 beats 0 (1) and ties twice with 1 (0.5 + 0.5); 2, 3 and 4 each beat 0, 1, 1 (3 each)
    e = stats.probability_of_improvement([1, 2, 3, 4], [0, 1, 1, 5], reps=500)
    assert e.value == pytest.approx(11 / 16)
    assert e.low <= e.value <= e.high
    assert stats.probability_of_improvement([5, 6], [1, 2, 3], reps=200).value == 1.0
    assert stats.probability_of_improvement([1, 2], [1, 2], reps=200).value == pytest.approx(0.5)


def test_performance_profile_is_the_share_of_runs_above_each_threshold():
    taus = np.array([0.0, 1.5, 2.5, 10.0])
    p = stats.performance_profiles({"m": [1.0, 2.0, 3.0, 4.0]}, taus, reps=200)["m"]
    np.testing.assert_allclose(p["profile"], [1.0, 0.75, 0.5, 0.0])
    assert (p["low"] <= p["profile"] + 1e-12).all() and (p["profile"] <= p["high"] + 1e-12).all()


def test_curve_iqm_per_point():
    curves = {"m": np.array([[0.0, 1.0, 2.0], [0.0, 3.0, 4.0]])}
    band = stats.curve_estimates(curves, reps=200)["m"]
    np.testing.assert_allclose(band["iqm"], [0.0, 2.0, 3.0])
    assert band["low"].shape == (3,) and (band["low"] <= band["iqm"] + 1e-12).all()


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="non-empty"):
        stats.as_matrix([])
