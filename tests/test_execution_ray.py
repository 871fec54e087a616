"""The Ray executor on a local 2-CPU Ray: candidates run as tasks, results return, only the driver writes."""

from __future__ import annotations

import dataclasses
import os

import pytest

ray = pytest.importorskip("ray")

from forge.adapt.config import AdaptConfig  # noqa: E402
from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig  # noqa: E402
from forge.evolution.loop import run_evolution  # noqa: E402
from forge.evolution.store import RunStore  # noqa: E402
from forge.execution import CandidateJob  # noqa: E402
from forge.execution.ray_executor import RayExecutor  # noqa: E402
from forge.testing.synthetic import TRAINER, SyntheticDesigner, reward_source  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_ray_tasks_run_candidates_and_contain_failures(local_ray):
    jobs = [CandidateJob(id=f"j{i}", task="cheetah-run", reward_source=reward_source(0.2 * i), budget=40,
                         learner="forge-sf", seed=i, adapt_config=AdaptConfig(), uses_prior=False) for i in range(4)]
    jobs.append(dataclasses.replace(jobs[0], id="crash", reward_source=reward_source(0.1, "synthetic: crash")))
    jobs.append(dataclasses.replace(jobs[0], id="hang", reward_source=reward_source(0.1, "synthetic: hang")))
    results, events = {}, []
    ex = RayExecutor(TRAINER, timeout_s=8.0)
    try:
        ex.run(jobs, lambda j, r: results.__setitem__(j.id, r), lambda k, i, s: events.append((k, i)))
    finally:
        ex.close()
    assert ray.is_initialized()  # the executor did not own this Ray, so it left it running
    assert set(results) == {j.id for j in jobs}
    for i in range(4):
        r = results[f"j{i}"]
        assert r.ok and r.checkpoint is not None and r.metrics["pid"] != os.getpid()
    assert not results["crash"].ok and "Ray task failed" in results["crash"].error
    assert not results["hang"].ok and "wall-clock limit" in results["hang"].error
    assert ("start", "j0") in events


@pytest.mark.slow
def test_evolve_on_ray_matches_serial_and_only_the_driver_writes(local_ray, tmp_path):
    base = RunConfig(task="cheetah-run", designer="synthetic", trainer=TRAINER,
                     evolution=EvolutionConfig(generations=2, population=4, islands=2, budget=50, seed=4))
    serial = run_evolution(base, tmp_path / "serial", designer=SyntheticDesigner())
    on_ray = run_evolution(dataclasses.replace(base, executor=ExecutorConfig(kind="ray")), tmp_path / "ray",
                           designer=SyntheticDesigner())
    assert on_ray.best_fitness == serial.best_fitness and on_ray.winning_lineage == serial.winning_lineage
    store = RunStore(on_ray.run_dir)
    pids = set()
    for i in store.individual_ids():
        assert (store.ind(i) / "checkpoint" / "model.safetensors").is_file()
        pids.add(store.read_result(i) and __import__("json").loads((store.ind(i) / "metrics.json").read_text())["pid"])
    assert os.getpid() not in pids  # trained in Ray workers; the files above came back through the driver
    # jobs carry data only, never a path into the run directory
    assert not any("path" in f.name or "dir" in f.name for f in dataclasses.fields(CandidateJob))
