"""Pretraining watches its own health: a mean value past -1/(1-γ) or a φ loss that keeps growing is
warned about while it runs, recorded in the manifest, and shown by ``forge coverage``."""

from __future__ import annotations

import json
import logging

import numpy as np
from typer.testing import CliRunner

from forge.cli import build_app
from forge.prior import PriorConfig, pretrain
from forge.prior import health as H
from forge.prior.coverage import health_line

# the humanoid's cpu-preset pretraining before target bounding (φ loss and value mean per 1,000 steps)
DIVERGED = [(500, 0.41, -6.7), (1000, 1.6, -8.6), (2000, 10.7, -13.6), (3000, 43.0, -21.2), (4000, 378.0, -40.0),
            (5000, 878.0, -60.0), (10000, 323181.0, -181.0)]


def feed(rows, monitor=None):
    monitor = monitor or H.HealthMonitor(value_floor=-50.0)
    for step, loss, v in rows:
        monitor.observe({"step": step, "phi_loss": loss, "v_mean": v})
    return monitor


def test_the_diverged_humanoid_is_flagged_on_both_counts(caplog):
    with caplog.at_level(logging.WARNING, logger="forge.prior.health"):
        m = feed(DIVERGED)
    s = m.summary()
    assert not s["healthy"] and set(m.problems) == {"value_bound", "loss_growth"}
    assert s["phi_loss_first_step"] == 500 and s["phi_loss_growth"] == round(323181.0 / 0.41, 3)
    assert s["lowest_v_mean"] == -181.0 and s["value_floor"] == -50.0
    # each problem warned once, at the step it first showed: the loss at 2,000 (26x), the value at 5,000
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 2
    assert "step 2,000" in warnings[0] and "26x" in warnings[0] and "step 5,000" in warnings[1]


def test_a_healthy_training_stays_quiet_and_the_reference_is_step_500():
    m = feed([(100, 0.05, -2.0), (500, 0.86, -6.7), (5000, 2.4, -16.3), (10000, 3.3, -21.2)])  # the cheetah's
    s = m.summary()
    assert s["healthy"] and s["problems"] == [] and s["phi_loss_first_step"] == 500
    assert abs(s["phi_loss_growth"] - 3.3 / 0.86) < 1e-3
    assert health_line(s).startswith("health: healthy (phi loss 3.8x its first logged value")
    assert "UNHEALTHY" in health_line(feed(DIVERGED).summary())
    assert health_line(None).startswith("health: not recorded")


def test_a_non_finite_loss_is_a_problem():
    m = feed([(500, 0.4, -6.0), (1000, float("nan"), -7.0)])
    assert "non_finite" in m.problems


def test_a_few_hundred_steps_record_health_and_coverage_shows_it(tmp_path, monkeypatch, caplog):
    """A short real pretraining with the growth limit set below what any training shows: the run
    warns, the manifest says unhealthy, forge coverage prints it."""
    monkeypatch.setattr(H, "LOSS_GROWTH_LIMIT", 1.0001)
    config = PriorConfig.from_preset("cpu", train_steps=300, threads=1, hidden_dim=64, cov_samples=500, batch_size=64,
                                     **{"explore.steps": 1000, "explore.seed_steps": 1000, "phi.hidden_dim": 64,
                                        "explore.hidden_dim": 64, "rnd.hidden": 64, "rnd.out": 32,
                                        "explore.truncate_stuck": 0})
    out = tmp_path / "prior"
    with caplog.at_level(logging.WARNING, logger="forge.prior.health"):
        pretrain("cheetah", config, out, progress=False)
    health = json.loads((out / "manifest.json").read_text())["health"]
    rows = [json.loads(line) for line in (out / "train_metrics.jsonl").read_text().splitlines()]
    assert health["phi_loss_first_step"] == rows[0]["step"] and health["phi_loss_last_step"] == 300
    growth = rows[-1]["phi_loss"] / rows[0]["phi_loss"]
    assert np.isclose(health["phi_loss_growth"], growth, rtol=1e-3)
    assert health["healthy"] is (growth <= 1.0001)
    assert health["lowest_v_mean"] == min(r["v_mean"] for r in rows)
    assert health["lowest_v_min"] == min(r["v_min"] for r in rows)
    if not health["healthy"]:
        assert any("pretraining looks unhealthy" in r.getMessage() for r in caplog.records)
    res = CliRunner().invoke(build_app(), ["coverage", str(out)])
    assert res.exit_code == 0 and "health:" in res.output
    assert ("UNHEALTHY" in res.output) is (not health["healthy"])
    assert json.loads(CliRunner().invoke(build_app(), ["coverage", str(out), "--json"]).output)["health"] == health
