"""An LLM-designed run interrupted mid-generation resumes without asking the LLM anything twice.

A tiny OpenAI-compatible server on loopback (tests/fake_llm.py) answers every chat request with a
valid cheetah reward whose weight depends on the request, so different prompts get different rewards.
"""

from __future__ import annotations

import pytest

designers = pytest.importorskip("forge.designers")

from forge.evolution.config import EvolutionConfig, RunConfig  # noqa: E402
from forge.evolution.assembly import build_designer  # noqa: E402
from forge.evolution.loop import RunInterrupted, run_evolution  # noqa: E402
from forge.evolution.store import RunStore  # noqa: E402
from forge.execution.synthetic import TRAINER  # noqa: E402

from helpers import InProcessExecutor  # noqa: E402


@pytest.fixture
def server(chat_server):
    return chat_server


def cfg(url: str) -> RunConfig:
    return RunConfig(task="cheetah-run", designer="llm", trainer=TRAINER, propose_workers=1,
                     llm={"base_url": url, "model": "fake", "api_key": "k", "max_retries": 0, "trial": False},
                     evolution=EvolutionConfig(generations=2, population=4, islands=2, budget=10, seed=3))


def test_interrupted_llm_run_resumes_from_the_cache(tmp_path, server):
    full = run_evolution(cfg(server.url), tmp_path / "full", executor=InProcessExecutor())
    uninterrupted = server.chats
    assert uninterrupted >= 4 + 4  # one initial request per child at least, then one per child
    assert (tmp_path / "full" / "llm_cache").is_dir()
    ref = RunStore(full.run_dir)

    server.chats = 0
    run = tmp_path / "int"
    store = RunStore(run)

    class StopAfterSecondAnswer:
        """The real LLM designer; Ctrl-C arrives right after its second mutation was answered."""

        def __init__(self, inner):
            self.inner, self.calls = inner, 0

        def initial(self, *a, **k):
            return self.inner.initial(*a, **k)

        def crossover(self, *a, **k):
            return self._stop(self.inner.crossover(*a, **k))

        def mutate(self, *a, **k):
            return self._stop(self.inner.mutate(*a, **k))

        def _stop(self, got):
            self.calls += 1
            if self.calls == 2:
                raise KeyboardInterrupt
            return got

    c = cfg(server.url)
    with pytest.raises(RunInterrupted):
        run_evolution(c, run, designer=StopAfterSecondAnswer(build_designer(c, store)), executor=InProcessExecutor())
    assert store.read_state()["status"] == "interrupted"
    out = run_evolution(c, run, executor=InProcessExecutor())
    assert server.chats == uninterrupted  # the answered-but-unsaved prompt came from RUN/llm_cache
    assert [store.reward_source(i) for i in store.individual_ids()] == [ref.reward_source(i) for i in ref.individual_ids()]
    assert out.best_fitness == full.best_fitness
    assert store.read_state()["costs"]["llm_tokens"]["total_tokens"] > 0
