"""End to end with the real parts: a tiny cheetah prior, the mutate designer, the FORGE learner."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from forge.adapt.checkpoint import Checkpoint
from forge.evolution.store import RunStore


def forge(*args: str, timeout: float = 400) -> str:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-m", "forge.cli", *args], env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stdout + p.stderr
    return p.stdout + p.stderr


@pytest.mark.slow
def test_forge_island_with_a_real_prior_and_learner(tmp_path):
    pytest.importorskip("forge.prior")
    pytest.importorskip("forge.designers")
    prior = tmp_path / "prior"
    forge("pretrain", "--embodiment", "cheetah", "--preset", "cpu", "--explore-steps", "1000", "--train-steps", "50",
          "--out", str(prior))
    run = tmp_path / "run"
    forge("evolve", "--task", "cheetah-run", "--prior", str(prior), "--generations", "2", "--population", "2",
          "--islands", "1", "--budget", "200", "--seed", "1", "--set", "adapt.eval_episodes=1",
          "--set", "adapt.relabel_size=1000", "--out", str(run))
    store = RunStore(run)
    assert store.read_state().status == "finished"
    for ident in store.individual_ids():
        r = store.read_result(ident)
        assert r["error"] is None, r["error"]
        assert r["env_steps"] == 200 and r["evaluation"]["mean_length"] > 0
        assert Checkpoint.load(store.ind(ident) / "checkpoint").kind == "forge-sf"
    child = store.read_lineage("g01-c00")
    assert child["init_from"] in ("g00-c00", "g00-c01")
    costs = store.read_state().costs
    assert costs["pretraining_env_steps"] == 1000 and costs["total_env_steps"] == 1000 + 4 * 200
    stats = json.loads((store.ind("g00-c00") / "component_stats.json").read_text())
    assert stats  # the learner's per-component statistics reached the store (and the next prompt)
    forge("report", str(run))
    assert (run / "report.html").is_file() and (run / "fitness.png").is_file()
