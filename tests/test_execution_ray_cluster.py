"""FORGE on a two-node Ray cluster on this machine (ray.cluster_utils.Cluster, one CPU per node):
candidates run on both nodes, only the driver writes the run, and a node removed mid-run costs no
child: its candidates train again on the other node and the population is the undisturbed one."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig  # noqa: E402
from forge.evolution.loop import run_evolution  # noqa: E402
from forge.evolution.store import RunStore  # noqa: E402
from forge.testing.synthetic import TRAINER, SyntheticDesigner  # noqa: E402

from helpers import InProcessExecutor  # noqa: E402


def config(address: str | None, kind: str = "ray", work: int = 400) -> RunConfig:
    # work only makes each candidate last long enough (about two seconds) to be caught mid-training;
    # the synthetic fitness does not depend on it
    return RunConfig(task="cheetah-run", designer="synthetic", trainer=TRAINER, trainer_options={"work_per_step": work},
                     evolution=EvolutionConfig(generations=2, population=4, islands=2, budget=60, seed=4),
                     executor=ExecutorConfig(kind=kind, ray_address=address))


def population(run) -> dict[str, float]:
    store = RunStore(run)
    return {i: store.read_result(i)["fitness"] for i in store.finished_ids()}


def remove_node_mid_candidate(cluster: Cluster, node, trace_dir) -> threading.Thread:
    """Kills the worker of a candidate training on ``node`` and takes the node out of the cluster (the
    synthetic learner leaves a file, named by its process, naming its node while it trains)."""
    def watch() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            for f in trace_dir.glob("*.running"):
                try:
                    if f.read_text() == node.node_id:
                        # the worker dies with its node: a raylet killed alone can leave its workers
                        # running long enough to deliver their results, and then nothing is lost
                        os.kill(int(f.stem.split(".")[0]), signal.SIGKILL)
                        cluster.remove_node(node, allow_graceful=False)
                        return
                except FileNotFoundError:
                    continue
            time.sleep(0.02)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_two_nodes_share_the_candidates_and_a_lost_node_costs_no_child(tmp_path, monkeypatch):
    trace_dir = tmp_path / "running"
    trace_dir.mkdir()
    monkeypatch.setenv("FORGE_SYNTHETIC_TRACE_DIR", str(trace_dir))  # the nodes' workers inherit it
    reference = run_evolution(config(None, "serial", work=0), tmp_path / "serial", designer=SyntheticDesigner(),
                              executor=InProcessExecutor())
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        second = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, log_to_driver=False)
        run_evolution(config(cluster.address), tmp_path / "two-nodes", designer=SyntheticDesigner())
        store = RunStore(tmp_path / "two-nodes")
        import json

        placed = {json.loads((store.ind(i) / "metrics.json").read_text())["worker_node"] for i in store.finished_ids()}
        assert len(placed) == 2, "candidates ran on both nodes"
        assert population(tmp_path / "two-nodes") == population(reference.run_dir)
        # a node taken away while candidates run on it: they train again on the node that is left
        watcher = remove_node_mid_candidate(cluster, second, trace_dir)
        run_evolution(config(cluster.address), tmp_path / "node-lost", designer=SyntheticDesigner())
        watcher.join(timeout=1)
        assert not watcher.is_alive(), "no candidate ever ran on the second node"
        lost = RunStore(tmp_path / "node-lost")
        results = [lost.read_result(i) for i in lost.finished_ids()]
        assert all(r["error"] is None for r in results), [r["error"] for r in results]
        assert len(results) == 8 and max(r["attempts"] for r in results) == 2
        assert population(tmp_path / "node-lost") == population(reference.run_dir)
    finally:
        ray.shutdown()
        cluster.shutdown()
