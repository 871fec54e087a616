"""An LLM-designed run interrupted mid-generation resumes without asking the LLM anything twice.

A tiny OpenAI-compatible server on loopback (forge.designers.loopback) answers every chat request with a
valid cheetah reward whose weight depends on the request, so different prompts get different rewards.
"""

from __future__ import annotations

import pytest

designers = pytest.importorskip("forge.designers")

from forge.evolution.config import EvolutionConfig, RunConfig  # noqa: E402
from forge.designers.llm_config import LLMConfig  # noqa: E402
from forge.evolution.assembly import build_designer  # noqa: E402
from forge.evolution.loop import RunInterrupted, run_evolution  # noqa: E402
from forge.evolution.store import RunStore  # noqa: E402
from forge.testing.synthetic import TRAINER  # noqa: E402

from helpers import FailsAfter, InProcessExecutor  # noqa: E402


@pytest.fixture
def server(chat_server):
    return chat_server


def cfg(url: str) -> RunConfig:
    return RunConfig(task="cheetah-run", designer="llm", trainer=TRAINER, propose_workers=1,
                     llm=LLMConfig(base_url=url, model="fake", api_key="k", max_retries=0, trial=False),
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

    c = cfg(server.url)
    # the real LLM designer; Ctrl-C arrives right after its second mutation was answered
    stops = FailsAfter(build_designer(c, store), 1, KeyboardInterrupt, answered=True)
    with pytest.raises(RunInterrupted):
        run_evolution(c, run, designer=stops, executor=InProcessExecutor())
    assert store.read_state().status == "interrupted"
    out = run_evolution(c, run, executor=InProcessExecutor())
    assert server.chats == uninterrupted  # the answered-but-unsaved prompt came from RUN/llm_cache
    assert [store.reward_source(i) for i in store.individual_ids()] == [ref.reward_source(i) for i in ref.individual_ids()]
    assert out.best_fitness == full.best_fitness
    assert store.read_state().costs["llm_tokens"]["total_tokens"] > 0
