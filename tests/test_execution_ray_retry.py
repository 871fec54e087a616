"""A lost worker is not a bad reward: the Ray executor trains the candidate again (a bounded number of
times, recorded), while a reward that raises still fails at once. Local 2-CPU Ray, synthetic learner."""

from __future__ import annotations

import dataclasses

import pytest

ray = pytest.importorskip("ray")

from forge.adapt.config import AdaptConfig  # noqa: E402
from forge.execution import CandidateJob  # noqa: E402
from forge.execution.ray_executor import RayExecutor  # noqa: E402
from forge.testing.synthetic import TRAINER, reward_source, train  # noqa: E402


def test_a_worker_lost_mid_candidate_is_retried_and_a_raising_reward_is_not(tmp_path):
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        base = CandidateJob(id="plain", task="cheetah-run", reward_source=reward_source(0.4), budget=40,
                            learner="forge-sf", seed=3, adapt_config=AdaptConfig(), uses_prior=False)
        flag = tmp_path / "lost-once"
        jobs = [
            base,
            dataclasses.replace(base, id="lost-once", reward_source=reward_source(0.5, f"synthetic: lose-worker-once {flag}")),
            dataclasses.replace(base, id="always-dies", reward_source=reward_source(0.1, "synthetic: crash")),
            dataclasses.replace(base, id="raises", reward_source=reward_source(0.1, "synthetic: raise")),
        ]
        results, events = {}, []
        ex = RayExecutor(TRAINER, infra_retries=2)
        try:
            ex.run(jobs, lambda j, r: results.__setitem__(j.id, r), lambda k, i, s: events.append((k, i)))
        finally:
            ex.close()
        assert set(results) == {j.id for j in jobs}
        assert results["plain"].ok and results["plain"].attempts == 1
        once = results["lost-once"]
        assert once.ok and once.attempts == 2 and flag.exists()
        # the retried candidate trained exactly as an undisturbed one: same fitness as training it here
        expected = train(None, jobs[1].reward_source, None, 40, {}, seed=3).fitness
        assert once.fitness == pytest.approx(expected)
        dies = results["always-dies"]
        assert not dies.ok and dies.attempts == 3 and "after 3 attempts" in dies.error
        raises = results["raises"]
        assert not raises.ok and raises.attempts == 1 and "RuntimeError" in raises.error
        assert events.count(("retry", "lost-once")) == 1 and events.count(("retry", "always-dies")) == 2
    finally:
        ray.shutdown()



def test_a_task_never_blocks_on_ray_while_it_holds_its_cpu(monkeypatch):
    """A Ray task blocked in ray.get hands its CPU back and the scheduler starts another candidate on
    it, so a blocking report made two cores run three candidates. The task body only sends."""
    from forge.execution import ray_executor

    class Context:
        def get_assigned_resources(self):
            return {"CPU": 1.0}

        def get_node_id(self):
            return "node-a"

    sent = []

    class Events:
        class report:  # noqa: N801 - mirrors an actor method handle
            @staticmethod
            def remote(*args):
                sent.append(args)
                return object()

    blocked = []

    def no_blocking(*args, **kwargs):  # recorded, not raised: the task body swallows report errors
        blocked.append(args)

    monkeypatch.setattr(ray, "get_runtime_context", lambda: Context())
    monkeypatch.setattr(ray, "get", no_blocking)
    monkeypatch.setattr(ray, "wait", no_blocking)
    job = CandidateJob(id="c", task="cheetah-run", reward_source=reward_source(0.3), budget=40,
                       learner="forge-sf", seed=1, adapt_config=AdaptConfig(), uses_prior=False)
    payload = ray_executor._task_body(job, TRAINER, None, Events, 1)
    assert payload["worker_node"] == "node-a" and sent[0] == ("start", "c", 0)
    assert blocked == []
