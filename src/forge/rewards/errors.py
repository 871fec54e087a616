"""The one error type of the reward pipeline.

A reward program is untrusted text written by a language model, so every way it can fail (no code
found, a syntax error, a forbidden import, a crash on a sample state, a time-out) ends in a
:class:`RewardError`. Its ``str`` is a single sentence meant for two readers at once: the
researcher at a terminal, and the LLM that gets the sentence back in a repair prompt. The
traceback or other long evidence lives in ``details`` so neither reader has to wade through it to
learn what went wrong.
"""

from __future__ import annotations

from forge.errors import ForgeError

STAGES = ("extract", "parse", "validate", "trial", "runtime")
"""Where a program failed, in pipeline order. Designers use it to phrase the repair request."""


class RewardError(ForgeError):
    """A reward program was rejected or failed while running.

    Attributes:
        stage: one of :data:`STAGES`.
        lineno: the offending line of the extracted source, when one is known.
        snippet: the offending code itself (shortened), when known.
        message: the reason without the line prefix.
        details: a traceback or other text worth showing the LLM; may be empty.
    """

    def __init__(
        self,
        message: str,
        *,
        stage: str,
        lineno: int | None = None,
        snippet: str | None = None,
        details: str = "",
    ) -> None:
        if stage not in STAGES:
            raise ValueError(f"unknown RewardError stage {stage!r}; expected one of {STAGES}")
        self.message = message
        self.stage = stage
        self.lineno = lineno
        self.snippet = snippet
        self.details = details
        super().__init__(self._sentence())

    def _sentence(self) -> str:
        parts = []
        if self.lineno is not None:
            parts.append(f"line {self.lineno}: ")
        if self.snippet:
            parts.append(f"`{self.snippet}` — ")
        parts.append(self.message)
        return "".join(parts)

    def __str__(self) -> str:
        return self._sentence()

    def __reduce__(self):  # keep keyword-only fields when the error crosses a process boundary
        return (_rebuild, (self.message, self.stage, self.lineno, self.snippet, self.details))

    def to_dict(self) -> dict:
        """JSON-ready form (what ``forge reward check --json`` and run directories record)."""
        return {
            "error": str(self),
            "stage": self.stage,
            "lineno": self.lineno,
            "message": self.message,
            "details": self.details,
        }


def _rebuild(message: str, stage: str, lineno: int | None, snippet: str | None, details: str) -> RewardError:
    return RewardError(message, stage=stage, lineno=lineno, snippet=snippet, details=details)


def where(stage: str, row: int | None) -> str:
    """" on row 12" at run time, " on sample state 3" in the trial; empty when no row is known."""
    if row is None:
        return ""
    return f" on sample state {row}" if stage == "trial" else f" on row {row}"


def shorten(code: str, limit: int = 60) -> str:
    """One line of code, trimmed for an error sentence."""
    code = " ".join(code.strip().split())
    return code if len(code) <= limit else code[: limit - 1] + "…"
