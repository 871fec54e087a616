"""The LLM designer against a real HTTP server on loopback that speaks the OpenAI chat API.

The fake server is a ``ThreadingHTTPServer`` in a thread. Each test scripts its replies (text,
HTTP errors, delays, malformed bodies) and then inspects the requests it recorded, so the whole
path (openai client, retries, repairs, cache, concurrency) runs exactly as against vLLM.
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable

import pytest
from typer.testing import CliRunner

from forge.designers import LLMConfig, LLMDesigner, LLMError, ParentInfo, make_designer
from forge.rewards import RewardError, validate_source
from forge.tasks import get_task

GOOD = '''import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    speed_weight = 1.0
    effort_temperature = 2.0
    speed = speed_weight * observation[..., 8]
    effort = 1.0 - np.exp(-np.sum(np.square(action), axis=-1) / effort_temperature)
    reward = speed - 0.1 * effort
    return reward, {"speed": speed, "effort": effort}
'''

GOOD_REPLY = f"I reward forward speed and charge a little for effort.\n\n```python\n{GOOD}```\n\nThat should run fast."


class FakeLLM:
    """Scripted OpenAI-compatible server. ``script`` items are consumed one per chat request:
    a string (the reply), or a dict with ``status``/``headers``/``body``/``raw``/``sleep``/``content``.
    With the script empty, ``responder(request_json)`` (default: GOOD_REPLY) answers."""

    def __init__(self) -> None:
        self.script: list[Any] = []
        self.responder: Callable[[dict], Any] = lambda req: GOOD_REPLY
        self.requests: list[dict] = []
        self.model_requests = 0
        self.lock = threading.Lock()
        self.in_flight = 0
        self.max_in_flight = 0
        self.delay_s = 0.0
        self.models = ["fake-model"]
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep pytest output clean
                pass

            def _send(self, status: int, body: bytes, headers: dict | None = None) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    for k, v in (headers or {}).items():
                        self.send_header(k, str(v))
                    self.end_headers()
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a timeout test)

            def do_GET(self) -> None:
                if self.path.rstrip("/").endswith("/models"):
                    with outer.lock:
                        outer.model_requests += 1
                    data = {"object": "list", "data": [{"id": m, "object": "model", "owned_by": "test"} for m in outer.models]}
                    self._send(200, json.dumps(data).encode())
                else:
                    self._send(404, b'{"error": {"message": "not found"}}')

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                request = json.loads(self.rfile.read(length) or b"{}")
                if not self.path.endswith("/chat/completions"):
                    self._send(404, b'{"error": {"message": "not found"}}')
                    return
                with outer.lock:
                    outer.requests.append(request)
                    item = outer.script.pop(0) if outer.script else None
                    outer.in_flight += 1
                    outer.max_in_flight = max(outer.max_in_flight, outer.in_flight)
                try:
                    if item is None:
                        item = outer.responder(request)
                    if isinstance(item, str):
                        item = {"content": item}
                    time.sleep(item.get("sleep", outer.delay_s))
                    if "raw" in item:
                        self._send(item.get("status", 200), item["raw"])
                        return
                    status = item.get("status", 200)
                    if status != 200:
                        body = item.get("body", {"error": {"message": f"scripted {status}", "type": "test"}})
                        self._send(status, json.dumps(body).encode(), item.get("headers"))
                        return
                    content = item["content"]
                    words = sum(len(m.get("content", "").split()) for m in request.get("messages", []))
                    data = {
                        "id": "chatcmpl-test", "object": "chat.completion", "created": 0, "model": request.get("model"),
                        "choices": [{"index": 0, "finish_reason": "stop",
                                     "message": {"role": "assistant", "content": content}}],
                        "usage": {"prompt_tokens": words, "completion_tokens": len(content.split()),
                                  "total_tokens": words + len(content.split())},
                    }
                    self._send(200, json.dumps(data).encode())
                finally:
                    with outer.lock:
                        outer.in_flight -= 1

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def config(self, **overrides: Any) -> LLMConfig:
        settings = dict(base_url=self.base_url, model="fake-model", api_key="test-key", backoff_base_s=0.01,
                        backoff_max_s=0.05, timeout_s=5.0, trial=False)
        settings.update(overrides)
        return LLMConfig(**settings)


@pytest.fixture
def fake_llm():
    server = FakeLLM()
    server.thread.start()
    try:
        yield server
    finally:
        server.server.shutdown()
        server.server.server_close()


@pytest.fixture(scope="module")
def cheetah():
    return get_task("cheetah-run")


def _all_text(messages: list[dict]) -> str:
    return "\n".join(m["content"] for m in messages)


# ------------------------------------------------------------------ normal operation


def test_normal_replies_are_validated_trialled_and_counted(fake_llm, cheetah):
    designer = LLMDesigner(fake_llm.config(trial=True))
    proposals = designer.initial(cheetah, 2, seed=7)
    assert [p.ok for p in proposals] == [True, True]
    p = proposals[0]
    assert "def compute_reward" in p.source and "observation[..., 8]" in p.source
    assert "forward speed" in p.rationale and "```" not in p.rationale
    assert p.operator == "initial" and p.repair_attempts == 0 and p.error is None
    assert p.response == GOOD_REPLY
    assert [m["role"] for m in p.messages] == ["system", "user"]
    assert len(fake_llm.requests) == 2
    body = fake_llm.requests[0]
    assert body["model"] == "fake-model" and body["temperature"] == 1.0
    assert isinstance(body["seed"], int) and body["seed"] != fake_llm.requests[1]["seed"]
    assert body["messages"] == p.messages or fake_llm.requests[1]["messages"] == p.messages
    # the system prompt states the task's facts
    assert "observation[8]" in body["messages"][0]["content"]
    assert "temperature" in body["messages"][0]["content"]
    usage = designer.usage.to_dict()
    assert usage["requests"] == 2 and usage["cache_hits"] == 0
    assert usage["prompt_tokens"] == sum(q.usage["prompt_tokens"] for q in proposals) > 0
    assert usage["completion_tokens"] == 2 * len(GOOD_REPLY.split())
    assert usage["latency_s"] > 0
    assert p.usage["requests"] == 1 and p.usage["completion_tokens"] == len(GOOD_REPLY.split())


def test_prose_with_several_code_blocks_keeps_the_reward_function(fake_llm, cheetah):
    reply = (
        "First a helper idea:\n```python\nspeed = observation[8]\n```\n"
        "Some more thoughts, then the function:\n"
        f"```python\n{GOOD}```\n"
        "And how I would test it:\n```\nprint(compute_reward(obs, act))\n```\n"
    )
    fake_llm.script = [reply]
    [p] = LLMDesigner(fake_llm.config()).initial(cheetah, 1, seed=0)
    assert p.ok, p.error
    assert "def compute_reward" in p.source and "print(" not in p.source
    assert "Some more thoughts" in p.rationale


def test_thinking_block_is_ignored(fake_llm, cheetah):
    fake_llm.script = ["<think>draft:\n```python\ndef compute_reward(observation):\n    import os\n```\n</think>\n" + GOOD_REPLY]
    [p] = LLMDesigner(fake_llm.config()).initial(cheetah, 1, seed=0)
    assert p.ok and p.repair_attempts == 0 and "import os" not in p.source


# ------------------------------------------------------------------ repairs


def test_broken_code_gets_the_error_back_and_is_repaired(fake_llm, cheetah):
    broken = "```python\nimport os\n\ndef compute_reward(observation):\n    return float(observation[8]), {}\n```"
    with pytest.raises(RewardError) as info:
        validate_source("import os\n\ndef compute_reward(observation):\n    return float(observation[8]), {}\n", cheetah)
    expected = str(info.value)
    fake_llm.script = [broken, GOOD_REPLY]
    [p] = LLMDesigner(fake_llm.config()).mutate(cheetah, ParentInfo("p1", GOOD, 1.0), 1, seed=3)
    assert p.ok and p.repair_attempts == 1 and p.operator == "mutation" and p.parents == ("p1",)
    assert len(fake_llm.requests) == 2
    second = fake_llm.requests[1]["messages"]
    assert second[-2] == {"role": "assistant", "content": broken}
    assert second[-1]["role"] == "user" and expected in second[-1]["content"]
    assert fake_llm.requests[0]["messages"] == second[:-2]  # the repair extends the same conversation


def test_runtime_error_found_by_the_trial_is_sent_back(fake_llm, cheetah):
    crashing = (
        "```python\nimport numpy as np\n\ndef compute_reward(observation):\n"
        "    speed = observation[..., 8]\n    return speed + observation[..., 40], {'speed': speed}\n```"
    )
    fake_llm.script = [crashing, GOOD_REPLY]
    [p] = LLMDesigner(fake_llm.config(trial=True)).initial(cheetah, 1, seed=1)
    assert p.ok and p.repair_attempts == 1
    repair = fake_llm.requests[1]["messages"][-1]["content"]
    assert "IndexError" in repair or "index" in repair.lower()


def test_garbage_replies_give_up_with_an_error(fake_llm, cheetah):
    fake_llm.responder = lambda req: "I am sorry, I cannot write code today."
    [p] = LLMDesigner(fake_llm.config(max_repairs=2)).initial(cheetah, 1, seed=0)
    assert not p.ok and p.source == "" and p.error and "3 replies" in p.error
    assert p.repair_attempts == 2 and len(fake_llm.requests) == 3
    assert p.response == "I am sorry, I cannot write code today."


def test_malformed_http_bodies_are_retried(fake_llm, cheetah):
    fake_llm.script = [{"raw": b"<html>bad gateway</html>"}, {"raw": b'{"choices": []}'}, GOOD_REPLY]
    designer = LLMDesigner(fake_llm.config())
    [p] = designer.initial(cheetah, 1, seed=0)
    assert p.ok and p.repair_attempts == 0 and p.usage["retries"] == 2
    assert len(fake_llm.requests) == 3


# ------------------------------------------------------------------ transport


def test_rate_limit_then_success(fake_llm, cheetah):
    fake_llm.script = [{"status": 429, "headers": {"Retry-After": "0"}}, {"status": 503}, GOOD_REPLY]
    sleeps: list[float] = []
    designer = LLMDesigner(fake_llm.config(backoff_base_s=0.01), sleep=sleeps.append)
    [p] = designer.initial(cheetah, 1, seed=0)
    assert p.ok and len(fake_llm.requests) == 3 and p.usage["retries"] == 2
    assert len(sleeps) == 2 and 0.005 <= sleeps[0] <= 0.015 and 0.01 <= sleeps[1] <= 0.03  # exponential, jittered
    assert designer.usage.to_dict()["requests"] == 1


def test_timeout_is_retried(fake_llm, cheetah):
    fake_llm.script = [{"sleep": 1.5, "content": GOOD_REPLY}, GOOD_REPLY]
    started = time.monotonic()
    [p] = LLMDesigner(fake_llm.config(timeout_s=0.3)).initial(cheetah, 1, seed=0)
    assert p.ok and p.usage["retries"] == 1 and len(fake_llm.requests) == 2
    assert time.monotonic() - started < 1.4  # it did not wait for the slow reply


def test_persistent_timeouts_stop_the_designer_instead_of_failing_the_reward(fake_llm, cheetah):
    """A server that outlasts the retries is down, not a judge of the reward: the designer raises
    (the run stops and asks again on resume) and names the setting that waits longer."""
    fake_llm.responder = lambda req: {"sleep": 0.6, "content": GOOD_REPLY}
    with pytest.raises(LLMError) as info:
        LLMDesigner(fake_llm.config(timeout_s=0.2, max_retries=1)).initial(cheetah, 1, seed=0)
    message = str(info.value)
    assert "kept failing" in message and "over 2 tries" in message and "FORGE_LLM_MAX_RETRIES" in message


def test_bad_request_fails_only_the_proposal(fake_llm, cheetah):
    fake_llm.script = [{"status": 400, "body": {"error": {"message": "prompt too long"}}}]
    [p] = LLMDesigner(fake_llm.config()).initial(cheetah, 1, seed=0)
    assert not p.ok and "HTTP 400" in p.error and len(fake_llm.requests) == 1


def test_unreachable_endpoint_names_the_setting(cheetah):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again on exit: nothing listens there
    config = LLMConfig(base_url=f"http://127.0.0.1:{port}/v1", model="m", max_retries=1, backoff_base_s=0.001, trial=False)
    with pytest.raises(LLMError) as info:
        LLMDesigner(config).initial(cheetah, 2, seed=0)
    message = str(info.value)
    assert "FORGE_LLM_BASE_URL" in message and str(port) in message and "\n" not in message


def test_missing_endpoint_and_bad_key_name_their_settings(fake_llm, cheetah, monkeypatch):
    monkeypatch.delenv("FORGE_LLM_BASE_URL", raising=False)
    with pytest.raises(LLMError, match="FORGE_LLM_BASE_URL"):
        LLMDesigner(LLMConfig.from_env())
    fake_llm.responder = lambda req: {"status": 401}
    with pytest.raises(LLMError, match="FORGE_LLM_API_KEY"):
        LLMDesigner(fake_llm.config()).initial(cheetah, 1, seed=0)


def test_model_is_discovered_when_not_configured(fake_llm, cheetah):
    fake_llm.models = ["served-model", "other"]
    designer = LLMDesigner(fake_llm.config(model=None))
    [p] = designer.initial(cheetah, 1, seed=0)
    assert p.ok and fake_llm.requests[0]["model"] == "served-model" and fake_llm.model_requests == 1


def test_requests_in_flight_are_bounded(fake_llm, cheetah):
    fake_llm.delay_s = 0.15
    designer = LLMDesigner(fake_llm.config(max_in_flight=2))
    proposals = designer.initial(cheetah, 5, seed=0)
    assert all(p.ok for p in proposals)
    assert fake_llm.max_in_flight == 2
    assert len({r["seed"] for r in fake_llm.requests}) == 5


# ------------------------------------------------------------------ cache


def test_identical_second_run_is_served_from_the_cache(fake_llm, cheetah, tmp_path):
    broken = "```python\ndef compute_reward(observation):\n    return observation[8] +, {}\n```"
    fake_llm.script = [broken]  # one of the two proposals needs a repair: repairs are cached too
    config = fake_llm.config(cache_dir=tmp_path / "cache")
    parent = ParentInfo("p", GOOD, 0.5, "speed: mean 1.0")
    first = LLMDesigner(config).mutate(cheetah, parent, 2, seed=11)
    asked = len(fake_llm.requests)
    assert asked == 3 and all(p.ok for p in first)
    fake_llm.responder = lambda req: pytest.fail("the second run must not ask the server")  # type: ignore[return-value]
    again = LLMDesigner(config)
    second = again.mutate(cheetah, parent, 2, seed=11)
    assert len(fake_llm.requests) == asked
    assert [p.source for p in second] == [p.source for p in first]
    assert [p.repair_attempts for p in second] == [p.repair_attempts for p in first]
    assert again.usage.to_dict()["requests"] == 0 and again.usage.to_dict()["cache_hits"] == 3
    # a different seed is a different request
    fake_llm.responder = lambda req: GOOD_REPLY
    LLMDesigner(config).mutate(cheetah, parent, 1, seed=12)
    assert len(fake_llm.requests) == asked + 1


# ------------------------------------------------------------------ fitness in prompts


FITNESS_NUMBER = re.compile(r"3\.14|2\.718|fitness[^\n]{0,40}\d", re.I)


@pytest.mark.parametrize("no_fitness", [False, True])
def test_no_fitness_keeps_fitness_values_out_of_prompts(fake_llm, cheetah, no_fitness):
    parents = [ParentInfo("a", GOOD, 3.14159, "speed: 0.1 0.2 0.3"), ParentInfo("b", GOOD, 2.71828, "effort: 1 1 1")]
    designer = make_designer("llm", llm=fake_llm.config(), no_fitness=no_fitness)
    designer.mutate(cheetah, parents[0], 1, seed=0)
    designer.crossover(cheetah, parents, 1, seed=0)
    texts = [_all_text(r["messages"]) for r in fake_llm.requests]
    assert len(texts) == 2
    for text in texts:
        assert "speed: 0.1 0.2 0.3" in text  # component statistics are still shown
        assert bool(FITNESS_NUMBER.search(text)) is (not no_fitness)


def test_config_from_env(monkeypatch, tmp_path):
    monkeypatch.setenv("FORGE_LLM_BASE_URL", "http://example.invalid/v1")
    monkeypatch.setenv("FORGE_LLM_MODEL", "qwen")
    monkeypatch.setenv("FORGE_LLM_API_KEY", "secret")
    config = LLMConfig.from_env(model=None, temperature=0.5)
    assert (config.base_url, config.model, config.api_key, config.temperature) == ("http://example.invalid/v1", "qwen", "secret", 0.5)
    assert LLMConfig.from_env(model="other").model == "other"
    assert "secret" not in json.dumps(config.public(), default=str)
    assert make_designer("auto").name == "llm"
    monkeypatch.delenv("FORGE_LLM_BASE_URL")
    assert make_designer("auto").name == "mutate"


# ------------------------------------------------------------------ CLI


def test_propose_cli_with_the_llm(fake_llm, tmp_path, monkeypatch):
    from forge.cli import build_app

    monkeypatch.setenv("FORGE_LLM_BASE_URL", fake_llm.base_url)
    monkeypatch.setenv("FORGE_LLM_MODEL", "fake-model")
    out = tmp_path / "props"
    args = ["propose", "--task", "cheetah-run", "--designer", "llm", "-n", "2", "--out", str(out), "--no-trial"]
    result = CliRunner().invoke(build_app(), args)
    assert result.exit_code == 0, result.output
    assert (out / "00" / "reward.py").read_text().startswith("import numpy")
    assert "===== system =====" in (out / "00" / "prompt.txt").read_text()
    assert (out / "01" / "response.txt").read_text() == GOOD_REPLY
    assert json.loads((out / "proposals.json").read_text())["designer"] == "llm"
    # a second identical call is answered from OUT/llm-cache
    before = len(fake_llm.requests)
    assert CliRunner().invoke(build_app(), args).exit_code == 0
    assert len(fake_llm.requests) == before

    fake_llm.responder = lambda req: "no code here"
    bad = CliRunner().invoke(build_app(), args[:-3] + ["--out", str(tmp_path / "bad"), "--no-trial", "--seed", "5"])
    assert bad.exit_code == 1 and "every proposal failed" in " ".join(bad.output.split())


def test_propose_cli_unreachable_exits_with_one_sentence(tmp_path, monkeypatch):
    from forge.cli import build_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("FORGE_LLM_BASE_URL", f"http://127.0.0.1:{port}/v1")
    monkeypatch.setenv("FORGE_LLM_MODEL", "m")
    monkeypatch.setenv("FORGE_LLM_MAX_RETRIES", "0")
    result = CliRunner().invoke(build_app(), ["propose", "--task", "cheetah-run", "--designer", "llm", "-n", "1",
                                              "--out", str(tmp_path / "o"), "--no-trial"])
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert "FORGE_LLM_BASE_URL" in text and "cannot reach" in text and "Traceback" not in text


def test_an_overlong_reply_is_rejected_and_stored_small(fake_llm, cheetah, tmp_path):
    """A 1 MB reply is no reward; it fails its proposal after the repairs, and what the cache and the
    repair conversation keep of it stays bounded (it had grown to 33 MB through six repairs)."""
    fake_llm.responder = lambda req: "x" * 1_000_000
    cache = tmp_path / "cache"
    [p] = LLMDesigner(fake_llm.config(cache_dir=str(cache), max_repairs=5)).initial(cheetah, 1, seed=0)
    assert not p.ok and "characters long" in p.error
    stored = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file())
    assert stored < 2_000_000, stored  # six replies of at most 200,001 characters, no conversation of them
    sent = [len(json.dumps(r["messages"])) for r in fake_llm.requests]
    assert max(sent) < 20_000  # a repair never sends the bulk back
