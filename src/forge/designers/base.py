"""The contract every reward designer keeps, and the records it hands to evolution.

Evolution asks a designer for reward programs in three situations (generation 0, mutation of one
parent, crossover of several) and gets back :class:`Proposal` records. A proposal carries
everything the run directory must keep to explain and replay the candidate later: the source, the
designer's reasoning, the exact prompt and raw reply, the cost in tokens and time, and how many
repair rounds it took. A designer never raises for one bad proposal; it sets ``error`` instead, so a
single failed candidate costs that candidate only.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, Sequence, runtime_checkable

from forge.errors import ForgeError
from forge.tasks.spec import TaskSpec


class DesignerUnavailable(ForgeError):
    """The designer cannot answer at all right now (an LLM endpoint down, overloaded past its retries,
    refusing the key): not a verdict on any reward. A run stops on it, records nothing for the
    children left unanswered, and proposes them again on ``forge resume``."""


@dataclass
class Proposal:
    """One reward program proposed by a designer (or the reason none could be produced).

    ``source`` is the validated ``compute_reward`` module text, or ``""`` when ``error`` is set.
    ``messages`` is the chat prompt that produced it (``[]`` for offline designers) and ``response``
    the raw reply of the final attempt, so a user can audit exactly what the LLM saw and said.
    """

    source: str
    rationale: str
    operator: str
    messages: list[dict] = field(default_factory=list)
    response: str = ""
    usage: dict = field(default_factory=dict)
    repair_attempts: int = 0
    error: str | None = None
    parents: tuple[str, ...] = ()
    """Ids of the parents this proposal was derived from (empty for generation 0)."""

    @property
    def ok(self) -> bool:
        return self.error is None and bool(self.source)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["parents"] = list(self.parents)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Proposal":
        fields = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        fields["parents"] = tuple(fields.get("parents", ()))
        return cls(**fields)


@dataclass(frozen=True)
class ParentInfo:
    """What a designer may know about a parent: its code, its fitness and how its components behaved.

    ``component_stats`` and ``behaviour`` are already rendered text (the reward package and
    :func:`forge.tasks.holding.describe_held_pose` format them), so designers do not depend on how
    results are stored. ``fitness`` may be ``None`` (e.g. a file given on the
    command line); a designer running with ``no_fitness`` never shows it.
    """

    id: str
    source: str
    fitness: float | None = None
    component_stats: str = ""
    behaviour: str = ""  # what evaluation saw its policy do, rendered (e.g. that the body held one pose)


@runtime_checkable
class RewardDesigner(Protocol):
    """Proposes reward programs.

    ``seed`` makes offline designers and cached LLM runs reproducible: the same (task, parents, n,
    seed) gives the same proposals, and for the LLM the same requests, hence cache hits. So two calls
    that should give *different* children (two mutations of one parent in one generation, say) must
    pass different seeds, e.g. one derived from (run seed, generation, child index). Within one
    call the ``n`` proposals always differ from each other.
    """

    name: str

    def initial(self, task: TaskSpec, n: int, seed: int) -> list[Proposal]: ...

    def mutate(self, task: TaskSpec, parent: ParentInfo, n: int, seed: int) -> list[Proposal]: ...

    def crossover(self, task: TaskSpec, parents: Sequence[ParentInfo], n: int, seed: int) -> list[Proposal]: ...


class UsageCounter:
    """Running totals of what a designer spent: requests, tokens, seconds waited and cache hits.

    Thread-safe because the LLM designer updates it from several worker threads at once. Only real
    HTTP requests add tokens and latency; a reply served from the cache counts as a cache hit, so a
    resumed run shows what it actually cost.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.requests = 0
        self.prompt_tokens = 0
        self.completion_tokens = 0
        self.latency_s = 0.0
        self.cache_hits = 0

    def add(
        self,
        *,
        requests: int = 0,
        prompt_tokens: int = 0,
        completion_tokens: int = 0,
        latency_s: float = 0.0,
        cache_hits: int = 0,
    ) -> None:
        with self._lock:
            self.requests += int(requests)
            self.prompt_tokens += int(prompt_tokens)
            self.completion_tokens += int(completion_tokens)
            self.latency_s += float(latency_s)
            self.cache_hits += int(cache_hits)

    def to_dict(self) -> dict[str, Any]:
        with self._lock:
            return {
                "requests": self.requests,
                "prompt_tokens": self.prompt_tokens,
                "completion_tokens": self.completion_tokens,
                "latency_s": round(self.latency_s, 6),
                "cache_hits": self.cache_hits,
            }

    def __repr__(self) -> str:
        return f"UsageCounter({self.to_dict()})"


def empty_usage() -> dict[str, Any]:
    """The per-proposal usage record of a proposal that needed no LLM."""
    return {"prompt_tokens": 0, "completion_tokens": 0, "requests": 0, "latency_s": 0.0, "cache_hits": 0}


def stable_hash(*parts: str) -> int:
    """A process-independent 64-bit hash (Python's ``hash`` is salted per process, so seeds built from
    it would differ between a run and its resume)."""
    digest = hashlib.sha256("\x1f".join(parts).encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "little")


def provenance_header(text: str) -> str:
    """``text`` as the comment block the offline designer puts above a program it wrote
    (``# forge mutation: rescaled ...``): the program says how it was made wherever it is read."""
    return "\n".join(f"# {line}" if line else "#" for line in text.splitlines()) + "\n"


def strip_provenance(source: str) -> str:
    """``source`` without the ``# forge ...`` lines at its top (the operator's own words, which differ
    between a parent and its child even where the programs do not)."""
    lines = source.splitlines(keepends=True)
    i = 0
    while i < len(lines) and lines[i].startswith("# forge"):
        i += 1
    return "".join(lines[i:])


def seed_stream(operator: str) -> str:
    """The name an operator's random draws (and LLM sampling seeds) are keyed on. The mutation
    operator's stream keeps the name it had when proposals called it "mutate", so runs and reply
    caches made before the rename reproduce."""
    return "mutate" if operator == "mutation" else operator


def check_count(n: int) -> int:
    """Designers are asked for ``n`` proposals; a negative count is a caller bug, zero is fine."""
    if int(n) < 0:
        raise ValueError(f"the number of proposals must be >= 0, got {n}")
    return int(n)
