"""The serial executor contains a crash, a hang and an exception to the one candidate that caused it."""

from __future__ import annotations

import os

import numpy as np

from forge.adapt.config import AdaptConfig
from forge.adapt.checkpoint import Checkpoint
from forge.execution import CandidateJob, SerialExecutor, make_executor
from forge.execution.jobs import payload_to_result, result_to_payload, run_job
from forge.software import software
from forge.testing.synthetic import TRAINER, reward_source, train


def job(ident: str, src: str, init: bytes | None = None, budget: int = 50) -> CandidateJob:
    return CandidateJob(id=ident, task="cheetah-run", reward_source=src, budget=budget, learner="forge-sf",
                        seed=1, adapt_config=AdaptConfig(), init=init, uses_prior=False)


def test_crash_hang_and_exception_cost_only_their_candidate():
    good = reward_source(0.7)
    jobs = [
        job("ok1", good),
        job("crash", reward_source(0.7, "synthetic: crash")),
        job("ok2", good),
        job("hang", reward_source(0.7, "synthetic: hang")),
        job("raise", reward_source(0.7, "synthetic: raise")),
        job("ok3", good),
    ]
    results, events = {}, []
    with SerialExecutor(TRAINER, timeout_s=2.5) as ex:
        ex.run(jobs, lambda j, r: results.__setitem__(j.id, r), lambda k, i, s: events.append((k, i, s)))
    assert ex.log_path in results["crash"].error
    os.unlink(ex.log_path)  # kept because a failure message points at it
    assert list(results) == [j.id for j in jobs]
    for ok in ("ok1", "ok2", "ok3"):
        assert results[ok].ok and results[ok].checkpoint is not None
        assert results[ok].fitness == results["ok1"].fitness  # same reward, same seed, fresh worker or not
    assert "died" in results["crash"].error and "exit code 3" in results["crash"].error
    assert "simulated segfault" in results["crash"].error  # the worker's last output is quoted
    assert "wall-clock limit" in results["hang"].error and results["hang"].wall_time_s >= 2.5
    assert "RuntimeError" in results["raise"].error and "Traceback" in results["raise"].error
    for bad in ("crash", "hang", "raise"):
        assert results[bad].fitness == 0.0 and results[bad].checkpoint is None
    assert ("start", "ok1", 0) in events and any(k == "progress" for k, _, _ in events)
    # the candidates ran in a child process, never in the driver
    assert results["ok1"].metrics["pid"] != os.getpid()


def test_inherited_checkpoint_reaches_the_learner_and_returns_as_bytes():
    parent = Checkpoint("forge-sf", {"skill": np.array([2.0], dtype=np.float32)})
    results = {}
    ex = make_executor("serial", trainer=TRAINER, timeout_s=60)
    try:
        ex.run([job("child", reward_source(0.7), init=parent.to_bytes()), job("fresh", reward_source(0.7))],
               lambda j, r: results.__setitem__(j.id, r))
    finally:
        ex.close()
    assert results["child"].metrics["skill_in"] == 2.0
    assert results["child"].metrics["worker_software"] == software()  # what the worker ran, for the record
    assert results["child"].fitness > results["fresh"].fitness + 1.9
    assert float(results["child"].checkpoint.tensors["skill"][0]) == results["child"].fitness


def test_payload_round_trip_and_in_process_failure_capture():
    res = train(None, reward_source(0.3), None, 10, {}, seed=2)
    back = payload_to_result(result_to_payload(res))
    assert back.fitness == res.fitness and back.env_steps == 10
    assert back.checkpoint.tensors["skill"].tolist() == res.checkpoint.tensors["skill"].tolist()
    failed = payload_to_result(run_job(job("x", reward_source(0.3, "synthetic: raise")), TRAINER, None))
    assert not failed.ok and failed.fitness == 0.0
    unknown = payload_to_result(run_job(job("y", "x"), "no.such.module:fn", None))
    assert "cannot import trainer" in unknown.error


def test_a_job_stream_is_taken_as_it_fills():
    """The loop puts jobs in while the executor runs; iterating waits for each, and ends at finish()."""
    import threading
    import time

    from forge.execution import JobStream, as_stream

    stream = JobStream()
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.extend(j for j in stream))
    reader.start()
    stream.put("a")
    time.sleep(0.1)
    assert got == ["a"] and not stream.ended  # taken before the next one exists
    stream.put("b")
    stream.finish()
    reader.join(timeout=5)
    assert got == ["a", "b"] and stream.ended
    listed = as_stream(["x", "y"])
    assert listed.ready() == ["x", "y"] and listed.next(timeout=0) is None and listed.ended


def test_a_trainers_step_reports_reach_executors_as_steps_taken_so_far():
    """train_candidate reports each step it takes (progress(1)); an executor's events carry the total
    so far, so a throttled executor that forwards only some calls still shows where a candidate is."""
    from forge.adapt.candidate import CandidateResult

    def one_step_at_a_time(task, source, init, budget, config, *, learner, prior, seed, progress):
        for _ in range(budget):
            progress(1)
        return CandidateResult(fitness=1.0, checkpoint=None)

    seen: list[int] = []
    job = CandidateJob(id="c", task="cheetah-run", reward_source="", budget=7, learner="forge-sf", seed=0,
                       adapt_config=AdaptConfig(), uses_prior=False)
    run_job(job, one_step_at_a_time, None, seen.append)
    assert seen == [1, 2, 3, 4, 5, 6, 7]
