"""The real FORGE learner on a two-node Ray cluster on this machine, for a user task that exists only
in a --task-file whose own helper package reaches the workers through Ray's runtime_env: the prior
goes through the object store, the task file's text goes with each job, candidates train on both
nodes, and the population is the serial executor's for the same seed."""

from __future__ import annotations

import json
import sys

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

from forge.cli import build_app  # noqa: E402
from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig  # noqa: E402
from forge.adapt.config import AdaptConfig  # noqa: E402
from forge.evolution.loop import run_evolution  # noqa: E402
from forge.evolution.store import RunStore  # noqa: E402
from forge.tasks import unregister  # noqa: E402

HELPER = '''"""A package only the driver's machine has: the workers get it through executor.py_modules."""
TASK_NAME = "file-cheetah"
'''

TASK_FILE = '''"""cheetah-run under another name: a task the workers know only from this file."""
import dataclasses

from forge.tasks import get_task, register
from forge_cluster_helper import TASK_NAME

register(dataclasses.replace(get_task("cheetah-run"), name=TASK_NAME))
'''


def population(run_dir) -> dict[str, float]:
    store = RunStore(run_dir)
    return {i: store.read_result(i)["fitness"] for i in store.finished_ids()}


@pytest.mark.slow  # 40 s; the default suite keeps the synthetic two-node test (test_execution_ray_cluster.py)
def test_real_learner_task_file_and_its_package_on_two_nodes(tmp_path, monkeypatch):
    prior = tmp_path / "prior"
    result = CliRunner().invoke(build_app(), [
        "pretrain", "--embodiment", "cheetah", "--preset", "cpu", "--explore-steps", "600", "--train-steps", "30",
        "--out", str(prior), "--set", "threads=1", "--set", "cov_samples=500", "--set", "batch_size=64", "--quiet"])
    assert result.exit_code == 0, result.output
    package = tmp_path / "modules" / "forge_cluster_helper"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(HELPER)
    monkeypatch.syspath_prepend(str(package.parent))  # the driver has it; the nodes' workers do not
    task_file = tmp_path / "file_cheetah.py"
    task_file.write_text(TASK_FILE)

    def config(kind: str, address: str | None = None) -> RunConfig:
        return RunConfig(
            task="file-cheetah", prior=str(prior), designer="mutate", task_files=(str(task_file),),
            adapt=AdaptConfig.from_preset("cpu", eval_episodes=1, relabel_size=500, batch_size=64, torch_threads=1),
            evolution=EvolutionConfig(generations=2, population=2, islands=1, budget=150, seed=0),
            executor=ExecutorConfig(kind=kind, ray_address=address, py_modules=(str(package),) if kind == "ray" else ()),
        )

    try:
        serial = run_evolution(config("serial"), tmp_path / "serial")
        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        try:
            cluster.add_node(num_cpus=1)
            cluster.wait_for_nodes()
            # the executor opens the connection, so it can ship the helper package with the job
            out = run_evolution(config("ray", cluster.address), tmp_path / "two-nodes")
        finally:
            ray.shutdown()
            cluster.shutdown()
    finally:
        unregister("file-cheetah")
        sys.modules.pop("forge_cluster_helper", None)
    store = RunStore(out.run_dir)
    results = [store.read_result(i) for i in store.individual_ids()]
    assert len(results) == 4 and all(r["error"] is None for r in results), [r["error"] for r in results]
    nodes = {json.loads((store.ind(i) / "metrics.json").read_text())["worker_node"] for i in store.individual_ids()}
    assert len(nodes) == 2, "candidates trained on both nodes"
    assert store.read_lineage("g01-c00")["init_from"] in ("g00-c00", "g00-c01")  # a child inherited across nodes
    assert population(out.run_dir) == population(serial.run_dir)  # the serial executor's population
