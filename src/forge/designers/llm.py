"""The LLM designer: any OpenAI-compatible chat-completions endpoint writes the reward programs.

Why the moving parts exist:

* **Own retries.** The ``openai`` client is built with ``max_retries=0`` and this module retries
  timeouts, connection errors, 429 and 5xx itself, with exponential backoff and jitter, because a
  run of hours must ride out a restarting vLLM server or a rate-limited hosted API, and the policy
  (how long, what counts as transient) must be the same for every server.
* **Repairs.** Every reply goes through the reward package's extraction, validation and trial. A
  rejected reply is answered with the error text, and the model gets ``max_repairs`` chances to fix
  it before the proposal is given up with ``error`` set. One bad proposal never stops a run.
* **Cache.** Each request is keyed by (model, messages, temperature, seed, attempt) and its reply
  stored on disk, so ``forge resume`` replays answered prompts instead of paying for them again,
  and a cached run is reproducible even though sampling at temperature 1 is not.
* **Concurrency.** Up to ``max_in_flight`` proposals are worked on at once (one thread each, each
  with at most one request outstanding), which is what a batching server wants.
* **Fatal versus local errors.** An unreachable endpoint, a wrong key, an unknown model, or server
  errors, rate limits and timeouts that outlast the retries are the endpoint's failure, not the
  reward's, so they raise :class:`LLMError` (a ``DesignerUnavailable``) naming what to fix: a run
  stops on it and asks again on resume. A request the server refuses outright (400, e.g. a prompt too
  long) fails only its own proposal.

The settings live in :mod:`forge.designers.llm_config` and the pure reply-text helpers in
:mod:`forge.designers.replies`. What is left here is one state machine per proposal (ask, retry,
repair, cache) and the pool that runs them; split further, a reader would follow one request across
files.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

from forge.designers import prompts as P
from forge.designers.base import ParentInfo, Proposal, UsageCounter, check_count, seed_stream, stable_hash
from forge.designers.cache import ResponseCache, request_key
from forge.designers.checks import Checker, checker_for, reward_error_types
from forge.designers.llm_config import ENV_API_KEY, ENV_BASE_URL, ENV_MODEL, LLMConfig, LLMError
from forge.designers.replies import format_reward_error, rationale_from_reply, strip_thinking
from forge.rewards.extract import MAX_TEXT_CHARS
from forge.tasks.spec import TaskSpec

log = logging.getLogger(__name__)

class _RequestFailed(Exception):
    """One proposal's request failed for good (retries spent on a transient error, or a 4xx)."""


@dataclass
class _Totals:
    """Per-proposal usage, merged into the designer's counter as it goes."""

    prompt_tokens: int = 0
    completion_tokens: int = 0
    requests: int = 0
    latency_s: float = 0.0
    cache_hits: int = 0
    retries: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "requests": self.requests,
            "latency_s": round(self.latency_s, 6),
            "cache_hits": self.cache_hits,
            "retries": self.retries,
        }


class LLMDesigner:
    """Reward designer backed by an OpenAI-compatible chat endpoint (see the module docstring).

    ``checker`` replaces the reward package's gate (tests use it to count or to skip trials);
    ``client`` replaces the ``openai.OpenAI`` instance; ``sleep`` replaces ``time.sleep`` for backoff.
    """

    name = "llm"

    def __init__(
        self,
        config: LLMConfig | None = None,
        *,
        no_fitness: bool | None = None,
        checker: Checker | None = None,
        client: Any = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        config = (config if config is not None else LLMConfig()).resolved()  # unset fields: environment, defaults
        if no_fitness is not None:
            config = replace(config, no_fitness=bool(no_fitness))
        if not config.base_url and client is None:
            raise LLMError(
                f"no LLM endpoint is configured; set {ENV_BASE_URL} to an OpenAI-compatible server "
                "(e.g. http://localhost:8000/v1) or use the offline designer (--designer mutate)"
            )
        self.config = config
        self.usage = UsageCounter()
        self._checker = checker if checker is not None else checker_for(config.trial)
        self._client = client
        self._sleep = sleep
        self._model: str | None = config.model
        self._lock = threading.RLock()  # model discovery calls client() while holding it
        self._prompts: dict[str, P.PromptSet] = {}
        self._cache = ResponseCache(config.cache_dir) if config.cache_dir is not None else None

    @property
    def no_fitness(self) -> bool:
        return self.config.no_fitness

    # ---------------------------------------------------------------- public operations

    def initial(self, task: TaskSpec, n: int, seed: int) -> list[Proposal]:
        messages = P.initial_messages(task, self.prompts(task))
        return self._run(task, [messages] * check_count(n), seed, "initial", ())

    def mutate(self, task: TaskSpec, parent: ParentInfo, n: int, seed: int) -> list[Proposal]:
        messages = P.mutation_messages(task, self.prompts(task), parent, no_fitness=self.no_fitness)
        return self._run(task, [messages] * check_count(n), seed, "mutation", (parent.id,))

    def crossover(self, task: TaskSpec, parents: Sequence[ParentInfo], n: int, seed: int) -> list[Proposal]:
        messages = P.crossover_messages(task, self.prompts(task), list(parents), no_fitness=self.no_fitness)
        return self._run(task, [messages] * check_count(n), seed, "crossover", tuple(p.id for p in parents))

    def prompts(self, task: TaskSpec) -> P.PromptSet:
        with self._lock:
            if task.name not in self._prompts:
                self._prompts[task.name] = P.load_prompts(task, self.config.prompt_dir)
            return self._prompts[task.name]

    @property
    def model(self) -> str:
        """The model name requests use; asks the server's ``/models`` once when none is configured."""
        with self._lock:
            if self._model is None:
                self._model = self._discover_model()
            return self._model

    # ---------------------------------------------------------------- machinery

    def _run(
        self, task: TaskSpec, conversations: list[list[dict]], seed: int, operator: str, parents: tuple[str, ...]
    ) -> list[Proposal]:
        if not conversations:
            return []
        _ = self.model  # resolve (and fail fast on an unreachable server) before starting workers
        tag = seed_stream(operator)
        seeds = [stable_hash("forge-llm", str(seed), tag, str(i)) % (2**31 - 1) for i in range(len(conversations))]
        abort = threading.Event()
        workers = min(self.config.max_in_flight, len(conversations))
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="forge-llm") as pool:
            futures = [
                pool.submit(self._propose, task, msgs, s, operator, parents, abort)
                for msgs, s in zip(conversations, seeds)
            ]
            done, _pending = wait(futures, return_when=FIRST_EXCEPTION)
            failed = [f for f in done if f.exception() is not None]
            if failed:
                abort.set()
                for f in futures:
                    f.cancel()
                raise failed[0].exception()  # type: ignore[misc]
        return [f.result() for f in futures]

    def _propose(
        self,
        task: TaskSpec,
        messages: list[dict],
        seed: int,
        operator: str,
        parents: tuple[str, ...],
        abort: threading.Event,
    ) -> Proposal:
        totals = _Totals()
        conversation = [dict(m) for m in messages]
        rejected = reward_error_types()
        reply = ""
        last_error = ""
        attempts = self.config.max_repairs + 1
        for attempt in range(attempts):
            try:
                reply = self._complete(conversation, seed, attempt, totals, abort)
            except _RequestFailed as exc:
                return Proposal(
                    source="", rationale="", operator=operator, messages=conversation, response=reply,
                    usage=totals.as_dict(), repair_attempts=attempt, error=str(exc), parents=parents,
                )
            answer = strip_thinking(reply)
            try:
                source = self._checker(answer, task)
            except rejected as exc:
                last_error = format_reward_error(exc)
                log.info("reply %d of a %s proposal rejected: %s", attempt + 1, operator, str(exc))
                if attempt + 1 < attempts:
                    conversation = conversation + [
                        {"role": "assistant", "content": _as_repeated(reply)},
                        P.repair_message(task, self.prompts(task), last_error),
                    ]
                continue
            return Proposal(
                source=source, rationale=rationale_from_reply(reply), operator=operator, messages=conversation,
                response=reply, usage=totals.as_dict(), repair_attempts=attempt, error=None, parents=parents,
            )
        first_line = last_error.splitlines()[0] if last_error else "no usable reply"
        return Proposal(
            source="", rationale=rationale_from_reply(reply), operator=operator, messages=conversation, response=reply,
            usage=totals.as_dict(), repair_attempts=self.config.max_repairs,
            error=f"all {attempts} replies were rejected; the last because: {first_line}", parents=parents,
        )

    def _complete(
        self, conversation: list[dict], seed: int, attempt: int, totals: _Totals, abort: threading.Event
    ) -> str:
        """One reply for ``conversation``: from the cache, or from the server with retries."""
        model = self.model
        key = request_key(model, conversation, self.config.temperature, seed, attempt)
        if self._cache is not None:
            entry = self._cache.get(key)
            if entry is not None:
                totals.cache_hits += 1
                self.usage.add(cache_hits=1)
                return entry["content"]
        jitter = random.Random(stable_hash(key))
        last: BaseException | None = None
        unreachable = False
        for retry in range(self.config.max_retries + 1):
            if abort.is_set():
                raise _RequestFailed("cancelled because another request of this batch failed fatally")
            if retry:
                delay = min(self.config.backoff_max_s, self.config.backoff_base_s * 2 ** (retry - 1))
                delay *= 0.5 + jitter.random()
                delay = max(delay, _retry_after(last))
                totals.retries += 1
                self._sleep(min(delay, self.config.backoff_max_s))
            started = time.monotonic()
            try:
                content, usage = self._request(model, conversation, seed)
            except _Transient as exc:
                totals.latency_s += time.monotonic() - started
                self.usage.add(latency_s=time.monotonic() - started)
                last, unreachable = exc.cause, exc.unreachable
                log.warning("LLM request failed (%s); try %d of %d", exc, retry + 1, self.config.max_retries + 1)
                continue
            elapsed = time.monotonic() - started
            if len(content) > MAX_REPLY_CHARS:  # no reward is that long; keep what is stored bounded
                log.warning("an LLM reply of %d characters was cut to %d", len(content), MAX_REPLY_CHARS)
                content = content[:MAX_REPLY_CHARS]
            prompt_tokens, completion_tokens = usage
            totals.requests += 1
            totals.prompt_tokens += prompt_tokens
            totals.completion_tokens += completion_tokens
            totals.latency_s += elapsed
            self.usage.add(
                requests=1, prompt_tokens=prompt_tokens, completion_tokens=completion_tokens, latency_s=elapsed
            )
            if self._cache is not None:
                self._cache.put(key, {
                    "model": model, "seed": seed, "attempt": attempt, "temperature": self.config.temperature,
                    "messages": conversation, "content": content,
                    "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens},
                    "latency_s": elapsed,
                })
            return content
        tries = self.config.max_retries + 1
        if unreachable:
            raise LLMError(
                f"cannot reach the LLM endpoint {self.config.base_url} ({_describe(last)}) after {tries} tries; "
                f"start the server or set {ENV_BASE_URL} to its address"
            )
        # a server error, a rate limit or a timeout that outlasted every retry says nothing about the
        # reward it was asked for: the run stops and asks again on resume, rather than record a failure
        raise LLMError(
            f"the LLM endpoint {self.config.base_url} kept failing ({_describe(last)}) over {tries} tries; "
            f"wait for it to recover, or raise FORGE_LLM_MAX_RETRIES to wait longer"
        )

    # ---------------------------------------------------------------- the wire

    def client(self) -> Any:
        with self._lock:
            if self._client is None:
                import openai

                self._client = openai.OpenAI(
                    base_url=self.config.base_url,
                    api_key=self.config.api_key or "EMPTY",  # local servers want no key, the client wants one
                    max_retries=0,
                    timeout=self.config.timeout_s,
                )
            return self._client

    def _request(self, model: str, conversation: list[dict], seed: int) -> tuple[str, tuple[int, int]]:
        import openai

        kwargs: dict[str, Any] = {
            "model": model,
            "messages": conversation,
            "temperature": self.config.temperature,
            "seed": seed,
        }
        if self.config.max_tokens is not None:
            kwargs["max_tokens"] = int(self.config.max_tokens)
        try:
            response = self.client().chat.completions.create(**kwargs)
        except openai.APITimeoutError as exc:
            raise _Transient(exc, f"no reply within {self.config.timeout_s:g} s") from exc
        except openai.APIConnectionError as exc:
            raise _Transient(exc, "connection failed", unreachable=True) from exc
        except openai.APIStatusError as exc:
            self._raise_for_status(exc, model)
            raise  # not reached
        except openai.APIResponseValidationError as exc:
            raise _Transient(exc, "the server's reply was not a valid chat completion") from exc
        except ValueError as exc:  # a body that is not JSON at all
            raise _Transient(exc, "the server's reply was not JSON") from exc
        try:
            message = response.choices[0].message
            content = message.content
        except (AttributeError, IndexError, TypeError) as exc:
            raise _Transient(exc, "the server's reply held no message") from exc
        if content is None:
            content = ""
        if not isinstance(content, str):
            raise _Transient(TypeError(type(content).__name__), "the server's reply content was not text")
        usage = getattr(response, "usage", None)
        prompt_tokens = int(getattr(usage, "prompt_tokens", 0) or 0) if usage is not None else 0
        completion_tokens = int(getattr(usage, "completion_tokens", 0) or 0) if usage is not None else 0
        return content, (prompt_tokens, completion_tokens)

    def _raise_for_status(self, exc: Any, model: str) -> None:
        status = int(getattr(exc, "status_code", 0) or 0)
        if status == 429 or status >= 500 or status in (408, 409):
            raise _Transient(exc, f"HTTP {status}") from exc
        if status in (401, 403):
            raise LLMError(
                f"the LLM endpoint {self.config.base_url} refused the API key (HTTP {status}); "
                f"set {ENV_API_KEY} to a valid key"
            ) from None
        if status == 404:
            raise LLMError(
                f"the LLM endpoint {self.config.base_url} has no model {model!r} or no chat-completions route "
                f"(HTTP 404); check {ENV_MODEL} and that {ENV_BASE_URL} ends in /v1"
            ) from None
        raise _RequestFailed(f"the LLM endpoint refused the request (HTTP {status}): {_describe(exc)}") from None

    def _discover_model(self) -> str:
        """The first model the server lists (with the same retry policy as completions)."""
        import openai

        last: BaseException | None = None
        for retry in range(self.config.max_retries + 1):
            if retry:
                self._sleep(min(self.config.backoff_max_s, self.config.backoff_base_s * 2 ** (retry - 1)))
            try:
                listing = self.client().models.list()
                ids = [m.id for m in getattr(listing, "data", []) or [] if getattr(m, "id", None)]
            except openai.APIConnectionError as exc:  # includes timeouts
                last = exc
                continue
            except openai.APIStatusError as exc:
                status = int(getattr(exc, "status_code", 0) or 0)
                if status == 429 or status >= 500:
                    last = exc
                    continue
                raise LLMError(
                    f"cannot list the models of {self.config.base_url} (HTTP {status}); "
                    f"set {ENV_MODEL} to the model name to use"
                ) from None
            except Exception as exc:  # a server without a usable /models route
                raise LLMError(
                    f"cannot list the models of {self.config.base_url} ({_describe(exc)}); "
                    f"set {ENV_MODEL} to the model name to use"
                ) from None
            if not ids:
                raise LLMError(f"the LLM endpoint {self.config.base_url} lists no models; set {ENV_MODEL}")
            if len(ids) > 1:
                log.warning("%s serves %d models; using %r (set %s to choose)", self.config.base_url, len(ids), ids[0], ENV_MODEL)
            return ids[0]
        raise LLMError(
            f"cannot reach the LLM endpoint {self.config.base_url} ({_describe(last)}) after "
            f"{self.config.max_retries + 1} tries; start the server or set {ENV_BASE_URL} to its address"
        )


MAX_REPLY_CHARS = MAX_TEXT_CHARS + 1
"""A reply is kept to this many characters, one more than a reward text may have, so an overlong reply
is still rejected for its length while the run directory and the cache stay small (a 1 MB reply had
grown to 33 MB on disk through its repairs and their cache entries)."""


def _as_repeated(reply: str) -> str:
    """The assistant turn a repair conversation carries for ``reply``: the reply itself, or, for one
    too long to be a reward, a short note in its place (sending it back would only repeat the bulk)."""
    if len(reply) <= MAX_TEXT_CHARS:
        return reply
    return f"[my previous reply, {len(reply):,} characters or more, longer than a reward may be; not repeated]"


class _Transient(Exception):
    """A failure worth retrying; ``unreachable`` marks connection failures (no server at all)."""

    def __init__(self, cause: BaseException, what: str, unreachable: bool = False) -> None:
        super().__init__(what)
        self.cause = cause
        self.unreachable = unreachable


def _retry_after(exc: BaseException | None) -> float:
    """Seconds a 429/503 asked us to wait (``Retry-After``), or 0."""
    response = getattr(exc, "response", None)
    headers = getattr(response, "headers", None)
    if not headers:
        return 0.0
    try:
        return max(0.0, float(headers.get("retry-after", 0) or 0))
    except (TypeError, ValueError):
        return 0.0


def _describe(exc: BaseException | None) -> str:
    if exc is None:
        return "no error recorded"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
