"""A tiny evolve killed with SIGKILL at a random moment resumes to the run an uninterrupted one gives."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from forge.evolution.store import RunStore

def _designer() -> str:
    """The real offline mutation designer when this build has it, else the synthetic one."""
    try:
        from forge.designers import make_designer  # noqa: F401

        return "mutate"
    except ImportError:
        return "synthetic"


ARGS = [
    "evolve", "--task", "cheetah-run", "--designer", _designer(), "--generations", "3", "--population", "4",
    "--islands", "2", "--capacity", "3", "--budget", "200", "--seed", "11",
    "--set", "trainer=forge.testing.synthetic:train", "--set", "adapt.work_per_step=10",
    "--set", "migration_prob=0.5",
]


def _foreground_signals() -> None:
    # A suite started in the background (`.ci/run &`, nohup, cron) runs with SIGINT ignored, and an
    # ignored signal stays ignored across exec: Python would then never raise KeyboardInterrupt. The
    # CLI runs here as it does in a terminal, where Ctrl-C is delivered.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def forge(*args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "forge.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=_foreground_signals, **kw)


def finished(p: subprocess.Popen, timeout: float = 120) -> str:
    out, _ = p.communicate(timeout=timeout)
    assert p.returncode == 0, out
    return out


def snapshot(run: Path) -> dict:
    store = RunStore(run)
    state = store.read_state()
    results = {}
    for i in store.individual_ids():
        r = store.read_result(i)
        results[i] = (round(r["fitness"], 12), r["error"], store.reward_source(i), store.read_lineage(i))
    gens = [{k: g[k] for k in ("children", "database", "migration", "best")} for g in store.read_generations()]
    return {"database": state.database.to_dict(), "results": results, "generations": gens,
            "winner": store.read_winning_lineage()}


def test_sigkill_at_random_point_then_resume_matches_uninterrupted(tmp_path):
    t0 = time.monotonic()
    finished(forge(*ARGS, "--out", str(tmp_path / "full")))
    full_time = time.monotonic() - t0
    reference = snapshot(tmp_path / "full")
    assert len(reference["results"]) == 12

    rng = random.Random()
    kill_at = rng.uniform(0.3, 0.9) * full_time
    print(f"killing after {kill_at:.2f} s of a {full_time:.2f} s run")
    run = tmp_path / "killed"
    p = forge(*ARGS, "--out", str(run))
    time.sleep(kill_at)
    p.send_signal(signal.SIGKILL)
    p.communicate(timeout=30)
    store = RunStore(run)
    done_before = {i: (store.ind(i) / "result.json").stat().st_mtime_ns for i in store.finished_ids()}
    asked_before = {i: (store.ind(i) / "proposal.json").stat().st_mtime_ns
                    for i in store.individual_ids() if store.has_proposal(i)}
    if not store.exists():  # killed before the first state write: a fresh start is the resume
        finished(forge(*ARGS, "--out", str(run)))
    else:
        finished(forge("resume", str(run)))
    assert snapshot(run) == reference
    # nothing finished was redone, nothing answered was asked again
    for i, stamp in done_before.items():
        assert (store.ind(i) / "result.json").stat().st_mtime_ns == stamp, i
    for i, stamp in asked_before.items():
        assert (store.ind(i) / "proposal.json").stat().st_mtime_ns == stamp, i
    state = json.loads((run / "state.json").read_text())
    assert state["status"] == "finished" and state["costs"]["candidate_env_steps"] == 12 * 200


def test_resume_of_missing_directory_is_a_clear_error(tmp_path):
    out = finished_fail(forge("resume", str(tmp_path / "nothing")))
    assert "does not" in out and "exist" in out


def finished_fail(p: subprocess.Popen) -> str:
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 2, out
    return out


# SIGTERM to the whole process group (Slurm's preemption, `docker stop` of a container running forge)
# also covers SIGTERM to the driver alone (`kill`, `timeout`): the workers ignore it either way
STOPS = {
    "ctrl-c": (signal.SIGINT, False, "Ctrl-C"),
    "sigterm-to-the-group": (signal.SIGTERM, True, "SIGTERM"),
}


# the SIGTERM case runs with the slow tests: the default suite stops an experiment by SIGTERM
# (tests/test_experiment.py) and an evolution by Ctrl-C here
@pytest.mark.parametrize("stop", [pytest.param(name, marks=pytest.mark.slow) if name != "ctrl-c" else name
                                  for name in STOPS])
def test_ctrl_c_or_sigterm_stops_cleanly_and_resume_finishes(tmp_path, stop):
    sig, whole_group, named = STOPS[stop]
    run = tmp_path / "int"
    args = [a if a != "mutate" else "synthetic" for a in ARGS]  # the designer is not what this tests
    # about 1.5 s per candidate, so the run is still going when the signal arrives after two of twelve,
    # even if this process is descheduled for seconds
    args = [a if a != "adapt.work_per_step=10" else "adapt.work_per_step=300" for a in args]
    p = forge(*args, "--out", str(run), start_new_session=True)
    store = RunStore(run)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(store.finished_ids()) < 2:
        time.sleep(0.1)
    time.sleep(0.3)  # into the next candidate, so a worker is training when the signal comes
    if whole_group:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 130, out
    text = " ".join(out.split())
    assert "forge resume" in text and f"stopped by {named}" in text
    assert store.read_state().status == "interrupted"
    assert all(store.read_result(i)["error"] is None for i in store.finished_ids())  # the stop failed nobody
    finished(forge("resume", str(run)))
    assert store.read_state().status == "finished" and len(store.finished_ids()) == 12


@pytest.mark.slow
def test_sigterm_stops_a_run_on_ray_cleanly(tmp_path):
    """ray.init installs a SIGTERM handler that exits without saving; FORGE's is put back after it."""
    pytest.importorskip("ray")
    run = tmp_path / "ray"
    args = [a if a != "adapt.work_per_step=10" else "adapt.work_per_step=300" for a in ARGS]
    args = [a if a != "mutate" else "synthetic" for a in args]
    p = forge(*args, "--set", "executor.kind=ray", "--out", str(run), start_new_session=True)
    store = RunStore(run)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and len(store.finished_ids()) < 2:
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 130, out
    assert "stopped by SIGTERM" in " ".join(out.split())
    assert store.read_state().status == "interrupted"
    assert all(store.read_result(i)["error"] is None for i in store.finished_ids())
