"""The paper's three tasks end to end, each on a tiny budget: pretrain a prior, evolve 2 generations ×
2 children with the FORGE learner and with REvolve-auto, report, and evaluate the winner with a video."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from forge.adapt.checkpoint import Checkpoint
from forge.cli import build_app
from forge.evolution.store import RunStore

TASKS = {"humanoid-locomotion": "humanoid", "humanoid-standup": "humanoid", "adroit-door": "adroit"}
TINY_PRIOR = ["--set", "threads=1", "--set", "cov_samples=500", "--set", "batch_size=64", "--quiet"]
TINY_RUN = ["--generations", "2", "--population", "2", "--islands", "1", "--budget", "150", "--seed", "0",
            "--set", "adapt.eval_episodes=1", "--set", "adapt.relabel_size=500", "--set", "adapt.batch_size=64",
            "--set", "adapt.sac_hidden=32", "--set", "adapt.sac_batch_size=32", "--set", "adapt.torch_threads=1"]


def forge(*args: str) -> str:
    result = CliRunner().invoke(build_app(), list(args))
    assert result.exit_code == 0, result.output
    return result.output


# humanoid-standup shares its body, its prior and every step of the loop with humanoid-locomotion and
# its episodes never end early (the longest of the three): it runs with the slow tests
@pytest.mark.parametrize("task", [pytest.param(t, marks=pytest.mark.slow) if t == "humanoid-standup" else t
                                  for t in TASKS])
def test_task_end_to_end(task, tmp_path):
    prior = tmp_path / "prior"
    forge("pretrain", "--embodiment", TASKS[task], "--preset", "cpu", "--explore-steps", "600", "--train-steps", "30",
          "--out", str(prior), *TINY_PRIOR)
    runs = {}
    for method in ("forge-island", "revolve-auto"):
        run = tmp_path / method
        forge("evolve", "--task", task, "--prior", str(prior), "--method", method, *TINY_RUN, "--out", str(run))
        store = RunStore(run)
        assert store.read_state().status == "finished"
        results = [store.read_result(i) for i in store.individual_ids()]
        assert len(results) == 4 and all(r["error"] is None for r in results), [r["error"] for r in results]
        assert all(r["env_steps"] == 150 and r["evaluation"]["mean_length"] > 0 for r in results)
        kind = "forge-sf" if method == "forge-island" else "sb3-sac"
        assert Checkpoint.load(store.ind("g00-c00") / "checkpoint").kind == kind
        assert store.read_lineage("g01-c00")["init_from"] in (("g00-c00", "g00-c01") if method == "forge-island" else (None,))
        forge("report", str(run))
        assert (run / "report.html").stat().st_size > 2000 and (run / "fitness.svg").is_file()
        assert list((run / "tensorboard").glob("g00-c00/events.out.tfevents.*"))
        runs[method] = store
    best, fitness = runs["forge-island"].best()
    checkpoint = runs["forge-island"].ind(best) / "checkpoint"
    video = tmp_path / "winner.mp4"
    result = CliRunner().invoke(build_app(), ["evaluate", str(checkpoint), "--task", task,
                                              "--episodes", "1", "--json", "--video", str(video), "--video-steps", "30"])
    if result.exit_code == 0:
        assert video.stat().st_size > 1000
        payload = json.loads(result.output[result.output.index("{"):])
        assert payload["mean_length"] > 0
    else:  # no OpenGL platform for offscreen rendering: one sentence, exit 2
        assert result.exit_code == 2 and "rendering is not available" in " ".join(result.output.split())
