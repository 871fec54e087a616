"""Component statistics for prompts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forge.rewards import ComponentTracker, format_component_stats


def test_step_by_step_means_and_sums():
    t = ComponentTracker()
    for episode in range(3):
        for step in range(4):
            t.add_step({"speed": float(episode), "ctrl": 1.0})
        t.end_episode()
    s = t.summary()
    assert s["speed"]["episode_means"] == [0.0, 1.0, 2.0]
    assert s["speed"]["episode_sums"] == [0.0, 4.0, 8.0]
    assert (s["speed"]["min"], s["speed"]["mean"], s["speed"]["max"]) == (0.0, 1.0, 2.0)
    assert s["ctrl"]["episode_sums"] == [4.0, 4.0, 4.0]
    assert set(s["speed"]) == {"episode_means", "episode_sums", "min", "mean", "max"}
    json.dumps(s)


def test_ten_evenly_spaced_values_over_many_episodes():
    t = ComponentTracker()
    for e in range(100):
        t.add_episode_arrays({"x": np.full(5, float(e))})
    s = t.summary()["x"]
    assert len(s["episode_means"]) == 10
    assert s["episode_means"][0] == 0.0 and s["episode_means"][-1] == 99.0
    assert s["episode_means"] == sorted(s["episode_means"])
    assert s["episode_sums"][-1] == 5 * 99.0
    assert s["mean"] == pytest.approx(49.5)  # over all 100 episodes, not the 10 shown


def test_missing_and_nonfinite_values_count_as_zero():
    t = ComponentTracker()
    t.add_step({"a": 1.0})
    t.add_step({"a": float("nan"), "b": 2.0})
    t.end_episode()
    t.end_episode()  # no steps since the last close: nothing happens
    s = t.summary()
    assert t.episodes == 1
    assert s["a"]["episode_sums"] == [1.0] and s["a"]["episode_means"] == [0.5]
    assert s["b"]["episode_means"] == [1.0]


def test_running_episode_is_used_when_none_finished():
    t = ComponentTracker()
    t.add_step({"a": 3.0})
    assert t.summary()["a"]["episode_means"] == [3.0]
    assert ComponentTracker().summary() == {}


def test_format_is_compact_text():
    t = ComponentTracker()
    for e in range(12):
        t.add_episode_arrays({"forward": np.linspace(0, e, 10), "ctrl": np.full(10, 0.123456)})
    text = format_component_stats(t.summary())
    lines = text.splitlines()
    assert len(lines) == 3
    assert lines[1].startswith("- forward: mean per step [0, ")
    assert "min 0.123" in lines[2] and "max 0.123" in lines[2]
    assert format_component_stats({}) == "No reward components were recorded."
