"""Pure text helpers for LLM replies: what is reasoning, what is prose, how a rejection reads.

Kept apart from the request machinery in :mod:`forge.designers.llm` so they can be tested and
reused (e.g. by ``forge propose``) without a client.
"""

from __future__ import annotations

import re
from typing import Mapping

MAX_ERROR_CHARS = 3000
"""How much of a rejection (message plus traceback) is sent back; long tracebacks only burn tokens."""


_FENCE = re.compile(r"(```|~~~).*?(\1|\Z)", re.S)
_THINK = re.compile(r"<think>.*?(</think>|\Z)", re.S | re.I)


def strip_thinking(reply: str) -> str:
    """Drop ``<think>…</think>`` reasoning that some models (Qwen3, DeepSeek-R1) put before the
    answer: its draft code blocks must not be mistaken for the answer."""
    return _THINK.sub("", reply)


def rationale_from_reply(reply: str, limit: int = 4000) -> str:
    """The prose of a reply without its code blocks: the designer's stated reasons."""
    text = _FENCE.sub("", strip_thinking(reply))
    text = re.sub(r"\n{3,}", "\n\n", text).strip()
    return text[:limit]


def format_reward_error(exc: BaseException) -> str:
    """The rejection as the LLM should read it: the one-sentence reason, then any traceback."""
    message = str(exc).strip() or type(exc).__name__
    details = getattr(exc, "details", None)
    if details:
        if isinstance(details, Mapping):
            extra = "\n".join(f"{k}: {v}" for k, v in details.items() if v)
        elif isinstance(details, (list, tuple)):
            extra = "\n".join(str(d) for d in details if d)
        else:
            extra = str(details)
        extra = extra.strip()
        if extra and extra not in message:
            message = f"{message}\n\n{extra}"
    if len(message) > MAX_ERROR_CHARS:
        message = message[: MAX_ERROR_CHARS // 2] + "\n[...]\n" + message[-MAX_ERROR_CHARS // 2 :]
    return message
