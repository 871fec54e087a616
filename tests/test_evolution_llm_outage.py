"""An LLM outage is the endpoint's failure, never a bad reward: the run stops with the resume command,
records nothing for the children it could not ask about, and a resume once the server is back trains
and scores every one of them without sending an answered request twice."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from forge.cli import build_app
from forge.designers import DesignerUnavailable
from forge.evolution import build_run_config, resume_run, run_evolution
from forge.evolution.store import RunStore
from forge.testing.synthetic import TRAINER

from forge.designers.loopback import LoopbackChatServer
from helpers import InProcessExecutor

POPULATION = 3


def outage_config(server: LoopbackChatServer):
    llm = {**server.llm_settings(), "max_retries": 2, "backoff_base_s": 0.01, "backoff_max_s": 0.05}
    return build_run_config(task="cheetah-run", designer="llm", generations=2, population=POPULATION, islands=2,
                            budget=10, seed=5,
                            overrides=["trainer=" + TRAINER, *(f"llm.{k}={v}" for k, v in llm.items())])


@pytest.mark.parametrize("status", [500, 429])
def test_a_generation_asked_during_an_outage_is_asked_again_on_resume(tmp_path, status):
    down = {"on": False}
    server = LoopbackChatServer(failure=lambda n: status if down["on"] else None)
    run_dir = tmp_path / "run"
    store = RunStore(run_dir)
    cfg = outage_config(server)

    class GoesDownAfterGenerationZero(InProcessExecutor):
        def run(self, jobs, on_result, on_event=None):
            super().run(jobs, on_result, on_event)
            down["on"] = True  # generation 0 is trained; every request of generation 1 fails

    try:
        with pytest.raises(DesignerUnavailable, match=f"HTTP {status}|{status}") as stopped:
            run_evolution(cfg, run_dir, executor=GoesDownAfterGenerationZero())
        assert f"forge resume {run_dir}" in str(stopped.value)
        state = store.read_state()
        assert state.status == "stopped" and state.generation == 1
        g1 = [i for i in store.individual_ids() if i.startswith("g01")]
        assert not any(store.has_result(i) or store.has_proposal(i) for i in g1)  # nothing recorded as failed

        down["on"] = False  # the server is back
        out = resume_run(run_dir, executor=InProcessExecutor())
    finally:
        server.close()
    assert out.generations_done == 2 and store.read_state().status == "finished"
    g1 = [i for i in store.individual_ids() if i.startswith("g01")]
    assert len(g1) == POPULATION
    assert all(store.read_result(i)["error"] is None for i in g1)
    assert set(server.answered.values()) == {1}  # no answered request was sent again


def test_the_cli_stops_with_one_sentence_and_a_non_zero_status(tmp_path):
    server = LoopbackChatServer(failure=lambda n: 503)
    llm = {**server.llm_settings(), "max_retries": 1, "backoff_base_s": 0.01, "backoff_max_s": 0.02}
    try:
        res = CliRunner().invoke(build_app(), [
            "evolve", "--task", "cheetah-run", "--designer", "llm", "--population", "2", "--generations", "1",
            "--budget", "10", "--set", "trainer=" + TRAINER, *(x for k, v in llm.items() for x in ("--set", f"llm.{k}={v}")),
            "--out", str(tmp_path / "run")])
    finally:
        server.close()
    text = " ".join(res.output.split())
    assert res.exit_code == 2, res.output
    assert "kept failing" in text and "forge resume" in text and "Traceback" not in res.output
    assert not any(RunStore(tmp_path / "run").has_result(i) for i in RunStore(tmp_path / "run").individual_ids())
