"""Where the LLM is and how to talk to it: :class:`LLMConfig`, read from ``FORGE_LLM_*`` variables.

Kept apart from the designer so a run's configuration can check and resolve its LLM settings
without the request machinery (and so the settings have one home that docs/llm.md mirrors).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

from forge.designers.base import DesignerUnavailable
from forge.errors import ConfigError, ForgeError

ENV_BASE_URL = "FORGE_LLM_BASE_URL"
ENV_MODEL = "FORGE_LLM_MODEL"
ENV_API_KEY = "FORGE_LLM_API_KEY"
ENV_MAX_IN_FLIGHT = "FORGE_LLM_MAX_IN_FLIGHT"
ENV_NUMBERS = {
    "FORGE_LLM_TEMPERATURE": ("temperature", float),
    ENV_MAX_IN_FLIGHT: ("max_in_flight", int),
    "FORGE_LLM_MAX_RETRIES": ("max_retries", int),
    "FORGE_LLM_TIMEOUT_S": ("timeout_s", float),
    "FORGE_LLM_MAX_TOKENS": ("max_tokens", int),
}
"""Optional numeric settings also read by :meth:`LLMConfig.resolved`."""
BUILT_IN_DEFAULTS: dict[str, Any] = {"temperature": 1.0, "max_in_flight": 4, "max_retries": 5, "timeout_s": 120.0}
"""What a setting left None and unset in the environment resolves to."""

class LLMError(DesignerUnavailable):
    """The LLM endpoint cannot serve this run at all (unreachable, unauthorised, unknown model)."""


@dataclass(frozen=True)
class LLMConfig:
    """Where the LLM is and how to talk to it.

    ``base_url`` is the OpenAI-compatible root, usually ending in ``/v1``. With ``model`` unset the
    first model the server lists is used (vLLM, SGLang and llama.cpp serve exactly one). The
    backoff before retry ``k`` is ``min(backoff_max_s, backoff_base_s * 2**k)`` scaled by a jitter
    in [0.5, 1.5). ``trial=False`` skips the child-process trial run (validation only); runs keep it
    on. ``prompt_dir`` replaces the task's own prompt folder.
    """

    base_url: str | None = None
    """Root of the OpenAI-compatible API (``FORGE_LLM_BASE_URL``)."""
    model: str | None = None
    """Model name sent with each request; None: the first model the server lists."""
    api_key: str | None = None
    """Bearer token (``FORGE_LLM_API_KEY``); never written to a run directory."""
    temperature: float | None = None
    """Sampling temperature (``FORGE_LLM_TEMPERATURE``; default 1.0)."""
    max_in_flight: int | None = None
    """Proposals worked on at once, one request each (``FORGE_LLM_MAX_IN_FLIGHT``; default 4)."""
    max_repairs: int = 5
    """Times a rejected reply is sent back with its error before the proposal fails."""
    max_retries: int | None = None
    """Retries of one request on time-outs, connection errors, 429 and 5xx (``FORGE_LLM_MAX_RETRIES``; default 5)."""
    timeout_s: float | None = None
    """Seconds to wait for one reply (``FORGE_LLM_TIMEOUT_S``; default 120)."""
    cache_dir: str | Path | None = None
    """Folder of cached replies (a run uses RUN/llm_cache), so a resumed run never pays twice."""
    no_fitness: bool = False
    """Keep every fitness value out of the prompts (the no-fitness ablation)."""
    max_tokens: int | None = None
    """Cap on the reply length (``FORGE_LLM_MAX_TOKENS``); None: the server's default."""
    backoff_base_s: float = 1.0
    """First retry's backoff; it doubles per retry, with jitter."""
    backoff_max_s: float = 60.0
    """Longest backoff between retries."""
    trial: bool = True
    """Trial-run every reply's reward on sampled states in a child process before accepting it."""
    prompt_dir: str | Path | None = None
    """Prompt files to use instead of the task's own."""

    def __post_init__(self) -> None:
        checks = (("temperature", 0.0, "at least 0"), ("max_in_flight", 1, "at least 1"), ("max_repairs", 0, "at least 0"),
                  ("max_retries", 0, "at least 0"), ("max_tokens", 1, "at least 1"), ("backoff_base_s", 0.0, "at least 0"),
                  ("backoff_max_s", 0.0, "at least 0"))
        for name, low, words in checks:
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or value < low):
                raise ConfigError(f"LLM setting {name} must be a number {words}, got {value!r}")
        if self.base_url is not None and not str(self.base_url).startswith(("http://", "https://")):
            raise ConfigError(
                f"the LLM base URL {self.base_url!r} needs its scheme: set {ENV_BASE_URL} (or llm.base_url) to "
                f"http://{self.base_url} or https://{self.base_url}")
        if self.timeout_s is not None and (not isinstance(self.timeout_s, (int, float)) or self.timeout_s <= 0):
            raise ConfigError(f"LLM setting timeout_s must be a positive number of seconds, got {self.timeout_s!r}")

    def resolved(self, env: Mapping[str, str] | None = None) -> "LLMConfig":
        """These settings with every field left None filled: from ``FORGE_LLM_BASE_URL`` /
        ``FORGE_LLM_MODEL`` / ``FORGE_LLM_API_KEY`` and the numbers of ``ENV_NUMBERS``, then from
        ``BUILT_IN_DEFAULTS``. A run stores its settings unresolved, so the machine that resumes it
        supplies its own endpoint and key."""
        env = os.environ if env is None else env
        values: dict[str, Any] = {}
        for name, var in (("base_url", ENV_BASE_URL), ("model", ENV_MODEL), ("api_key", ENV_API_KEY)):
            if getattr(self, name) is None and env.get(var):
                values[name] = env[var]
        for var, (name, kind) in ENV_NUMBERS.items():
            raw = env.get(var)
            if getattr(self, name) is None and raw:
                try:
                    values[name] = kind(raw)
                except ValueError:
                    raise ForgeError(f"{var}={raw!r} is not a valid {kind.__name__}; fix or unset it") from None
        for name, default in BUILT_IN_DEFAULTS.items():
            if values.get(name, getattr(self, name)) is None:
                values[name] = default
        return replace(self, **values) if values else self

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> "LLMConfig":
        """``overrides`` resolved against the environment (:meth:`resolved`); an override of None
        keeps the environment's value, so CLI options left unset fall through to it."""
        unknown = set(overrides) - set(cls.__dataclass_fields__)
        if unknown:
            raise TypeError(f"LLMConfig has no setting(s) {sorted(unknown)}")
        return cls(**{k: v for k, v in overrides.items() if v is not None}).resolved(env)

    def with_(self, **changes: Any) -> "LLMConfig":
        return replace(self, **changes)

    def public(self) -> dict[str, Any]:
        """The settings worth recording in a run directory (never the API key)."""
        data = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "api_key"}
        data["api_key_set"] = bool(self.api_key)
        data["cache_dir"] = str(self.cache_dir) if self.cache_dir is not None else None
        data["prompt_dir"] = str(self.prompt_dir) if self.prompt_dir is not None else None
        return data
