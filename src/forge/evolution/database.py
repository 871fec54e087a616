"""The island database: REvolve's selection rules as small pure functions on plain data.

Every function here takes a :class:`Database` (immutable) plus an explicit ``numpy.random.Generator``
and returns a new database or a choice; nothing is mutated and nothing hides a global RNG. That is
what lets the loop derive each draw from (run seed, generation, child) and a resumed run replay the
very same decisions, and what lets the rules be unit-tested on hand-made populations.

Rules (docs/evolution.md, Algorithm 1 of the reference paper):

* generation 0: each child goes to a uniformly random island and is accepted;
* island selection: softmax(island mean fitness / T) over the islands holding enough members;
* parent selection: without replacement, softmax(fitness / T) within the chosen island;
* acceptance: a child joins its island iff its fitness is at least the island's mean (an empty island
  accepts anything), then the lowest member is evicted while the island is over capacity;
* migration: the weaker half of the islands (ranked by best fitness) keep only their best member and
  each receives a copy of the best member of a random stronger island.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np


@dataclass(frozen=True)
class Member:
    """One individual as the database sees it: an id (its run-directory folder) and its fitness."""

    id: str
    fitness: float

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "fitness": float(self.fitness)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Member":
        return cls(id=str(d["id"]), fitness=float(d["fitness"]))


@dataclass(frozen=True)
class Database:
    """Islands of members, each island in insertion order (oldest first).

    Insertion order matters only for ties: eviction removes the oldest of equally low members, so a
    newly accepted child is never evicted on a tie.
    """

    islands: tuple[tuple[Member, ...], ...] = field(default_factory=tuple)

    @property
    def n_islands(self) -> int:
        return len(self.islands)

    def members(self) -> list[Member]:
        """Every member of every island (a migrant copied to two islands appears twice)."""
        return [m for isl in self.islands for m in isl]

    def size(self) -> int:
        return sum(len(isl) for isl in self.islands)

    def to_dict(self) -> dict[str, Any]:
        return {"islands": [[m.to_dict() for m in isl] for isl in self.islands]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Database":
        return cls(islands=tuple(tuple(Member.from_dict(m) for m in isl) for isl in d["islands"]))


def empty_database(n_islands: int) -> Database:
    if n_islands < 1:
        raise ValueError(f"a database needs at least one island, got {n_islands}")
    return Database(islands=tuple(() for _ in range(n_islands)))


def softmax(values: Sequence[float], temperature: float) -> np.ndarray:
    """Numerically stable softmax(values / T); equal values (ties) get equal probability."""
    if temperature <= 0:
        raise ValueError(f"softmax temperature must be positive, got {temperature}")
    x = np.asarray(values, dtype=np.float64) / float(temperature)
    if x.size == 0:
        return x
    x = x - np.max(x)
    e = np.exp(x)
    return e / e.sum()


def island_mean(island: Sequence[Member]) -> float | None:
    """Mean fitness of an island, ``None`` when it is empty."""
    if not island:
        return None
    return float(np.mean([m.fitness for m in island]))


def island_best(island: Sequence[Member]) -> Member | None:
    """The fittest member; among ties the oldest (first inserted)."""
    if not island:
        return None
    return max(island, key=lambda m: m.fitness)  # max keeps the first of equal keys


def random_island(n_islands: int, rng: np.random.Generator) -> int:
    """Generation-0 placement: a uniformly random island."""
    return int(rng.integers(n_islands))


def eligible_islands(db: Database, min_members: int) -> list[int]:
    return [i for i, isl in enumerate(db.islands) if len(isl) >= max(1, min_members)]


def island_probabilities(db: Database, temperature: float, min_members: int = 1) -> dict[int, float]:
    """Selection probability of every island holding at least ``min_members`` members."""
    idx = eligible_islands(db, min_members)
    if not idx:
        return {}
    p = softmax([island_mean(db.islands[i]) for i in idx], temperature)  # type: ignore[misc]
    return {i: float(pi) for i, pi in zip(idx, p)}


def sample_island(db: Database, rng: np.random.Generator, temperature: float, min_members: int = 1) -> int | None:
    """An island drawn by softmax(mean fitness / T) among those with ``min_members``; ``None`` if none has."""
    probs = island_probabilities(db, temperature, min_members)
    if not probs:
        return None
    idx = list(probs)
    return int(idx[int(rng.choice(len(idx), p=np.fromiter(probs.values(), dtype=np.float64)))])


def sample_parents(island: Sequence[Member], k: int, rng: np.random.Generator, temperature: float) -> list[Member]:
    """Up to ``k`` distinct members drawn without replacement with softmax(fitness / T).

    An island with fewer than ``k`` members gives all of them (in sampled order); the loop then falls
    back from crossover to mutation rather than reuse one parent twice.
    """
    if k <= 0 or not island:
        return []
    k = min(k, len(island))
    p = softmax([m.fitness for m in island], temperature)
    picks = rng.choice(len(island), size=k, replace=False, p=p)
    return [island[int(i)] for i in picks]


def fittest(members: Sequence[Member]) -> Member | None:
    """The policy parent among sampled parents: highest fitness, the first sampled on a tie."""
    return island_best(members)


def global_best(db: Database) -> Member | None:
    """The fittest member over all islands (what every forge-elite child inherits); ties: first found."""
    return island_best(db.members())


def would_accept(island: Sequence[Member], fitness: float) -> bool:
    """A child joins iff its fitness is at least the island mean (an empty island takes anyone)."""
    mean = island_mean(island)
    return mean is None or fitness >= mean - 1e-12 * max(1.0, abs(mean))


def insert(
    db: Database, island: int, member: Member, capacity: int, *, force: bool = False
) -> tuple[Database, bool, tuple[Member, ...]]:
    """Offer ``member`` to ``island``: returns (new database, accepted?, evicted members).

    ``force`` accepts regardless of the mean (generation 0). After accepting, the lowest-fitness
    member is evicted while the island holds more than ``capacity``; among equally low members the
    oldest goes.
    """
    if capacity < 1:
        raise ValueError(f"island capacity must be at least 1, got {capacity}")
    current = db.islands[island]
    if not force and not would_accept(current, member.fitness):
        return db, False, ()
    members = list(current) + [member]
    evicted: list[Member] = []
    while len(members) > capacity:
        low = min(range(len(members)), key=lambda j: members[j].fitness)  # first (oldest) of ties
        evicted.append(members.pop(low))
    islands = list(db.islands)
    islands[island] = tuple(members)
    return replace(db, islands=tuple(islands)), True, tuple(evicted)


@dataclass(frozen=True)
class Migration:
    """What one migration did: which islands were reset and where their migrant came from."""

    reset: tuple[int, ...]
    moves: tuple[tuple[int, int, str], ...]  # (from island, to island, member id)

    def to_dict(self) -> dict[str, Any]:
        return {"reset": list(self.reset), "moves": [list(m) for m in self.moves]}


def rank_islands(db: Database) -> list[int]:
    """Island indices from weakest to strongest by best fitness; empty islands are weakest, ties by index."""
    def key(i: int) -> tuple[float, int]:
        best = island_best(db.islands[i])
        return (-np.inf if best is None else best.fitness, i)

    return sorted(range(db.n_islands), key=key)


def migrate(db: Database, rng: np.random.Generator, capacity: int | None = None) -> tuple[Database, Migration]:
    """Reset the weaker half of the islands and seed each with a migrant from a random stronger island.

    A reset island keeps only its best member (an empty one stays empty) and receives a copy of the
    best member of a stronger island chosen uniformly; the donor keeps its member. With fewer than two
    islands, or no non-empty stronger island, nothing changes.
    """
    n = db.n_islands
    if n < 2:
        return db, Migration((), ())
    order = rank_islands(db)
    weak, strong = order[: n // 2], order[n // 2 :]
    donors = [i for i in strong if db.islands[i]]
    if not donors:
        return db, Migration((), ())
    islands = list(db.islands)
    moves: list[tuple[int, int, str]] = []
    for w in sorted(weak):
        best = island_best(db.islands[w])
        kept = [] if best is None else [best]
        donor = int(donors[int(rng.integers(len(donors)))])
        migrant = island_best(db.islands[donor])
        assert migrant is not None
        if not any(m.id == migrant.id for m in kept):
            kept.append(migrant)
        if capacity is not None and len(kept) > capacity:  # capacity 1: keep the fitter of the two
            kept = [island_best(kept)]  # type: ignore[list-item]
        islands[w] = tuple(kept)
        moves.append((donor, w, migrant.id))
    return replace(db, islands=tuple(islands)), Migration(tuple(sorted(weak)), tuple(moves))
