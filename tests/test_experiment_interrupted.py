"""forge experiment as a process: a run killed inside a cell resumes to the uninterrupted result, and
SIGTERM stops it cleanly with every cell saved (a file of its own: these run whole experiments in
subprocesses, and beside the grid's tests they made one file the longest of the suite)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from forge.evolution.store import RunStore
from forge.experiment import cell_states

from helpers import TINY_EXPERIMENT as TINY
from helpers import experiment_snapshot as _snapshot


def _forge(*args: str) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "forge.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _experiment_args(root: Path, seeds: str = "0,1") -> list[str]:
    args = ["experiment", "--task", "cheetah-run", "--methods", "forge-island,prior-only", "--seeds", seeds,
            "--designer", "synthetic", "--no-report", "--out", str(root)]
    for item in TINY[1:]:
        args += ["--set", item]
    return [*args, "--set", "adapt.work_per_step=20", "--set", "generations=3"]


def test_killed_experiment_resumes_to_the_uninterrupted_result(tmp_path):
    full, killed = tmp_path / "full", tmp_path / "killed"
    p = _forge(*_experiment_args(full))
    assert p.wait(timeout=300) == 0, p.stdout.read()
    p = _forge(*_experiment_args(killed))
    deadline = time.monotonic() + 240
    first = killed / "forge-island" / "default" / "seed-0" / "state.json"
    second_cell = killed / "forge-island" / "default" / "seed-1" / "individuals"
    while time.monotonic() < deadline and not second_cell.is_dir():  # kill inside the second cell
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert json.loads(first.read_text())["status"] == "finished"
    states = {s.cell.path: s.status for s in cell_states(killed)}
    assert states["prior-only/default/seed-1"] == "pending"
    r = _forge("experiment", "resume", str(killed), "--no-report")
    assert r.wait(timeout=300) == 0, r.stdout.read()
    assert _snapshot(killed) == _snapshot(full)
    assert all(s.status == "finished" for s in cell_states(killed))


def test_sigterm_stops_an_experiment_cleanly_and_resume_finishes_it(tmp_path):
    root = tmp_path / "exp"
    p = _forge(*_experiment_args(root, seeds="0"))
    second_cell = RunStore(root / "prior-only" / "default" / "seed-0")
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not second_cell.finished_ids():  # stop inside the second cell
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 130, out
    assert "stopped by SIGTERM" in out and f"forge experiment resume {root}" in " ".join(out.split())
    states = {s.cell.path: s.status for s in cell_states(root)}
    assert states == {"forge-island/default/seed-0": "finished",
                      "prior-only/default/seed-0": "interrupted"}  # saved, not left "running"
    assert all(second_cell.read_result(i)["error"] is None for i in second_cell.finished_ids())
    r = _forge("experiment", "resume", str(root), "--no-report")
    assert r.wait(timeout=300) == 0, r.stdout.read()
    assert all(s.status == "finished" for s in cell_states(root))
