"""Planning a generation and selecting its survivors: pure functions of the database and the seed.

Every draw comes from ``SeedSequence(seed, spawn_key=(generation, child))``, so a resumed run plans
identically and the K children of a generation are independent (they can train in parallel).
Nothing here reads or writes files; :mod:`forge.evolution.loop` does that around these functions.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from forge.evolution import database as dbf
from forge.evolution.config import EvolutionConfig
from forge.evolution.methods import Method
from forge.evolution.ids import individual_id

MIGRATION_KEY = 1_000_000  # spawn-key slot for per-generation draws that belong to no child
INITIAL_KEY = 1_000_001  # spawn-key slot of the one designer call that writes a generation's initial rewards


# --- seeds -------------------------------------------------------------------------------------
def seed_sequence(seed: int, generation: int, slot: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(int(generation), int(slot)))


def rng_for(seed: int, generation: int, slot: int) -> np.random.Generator:
    return np.random.default_rng(seed_sequence(seed, generation, slot))


def int_seed(seed: int, generation: int, slot: int, stream: int = 0) -> int:
    """A 31-bit integer seed for a learner or designer, derived from (seed, generation, slot)."""
    state = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(generation), int(slot), 7 + stream))
    return int(state.generate_state(1)[0] & 0x7FFFFFFF)


# --- planning ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChildPlan:
    """Everything decided about a child before its reward exists."""

    id: str
    generation: int
    index: int
    operator: str  # initial | mutation | crossover
    island: int
    reward_parents: tuple[str, ...]
    policy_parent: str | None  # the fittest sampled parent (global best in forge-elite)
    init_from: str | None  # whose checkpoint it starts from; None = π0 / a fresh SAC
    train_seed: int
    designer_seed: int

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["reward_parents"] = list(self.reward_parents)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ChildPlan":
        return cls(**{**d, "reward_parents": tuple(d["reward_parents"])})


def n_islands(evo: EvolutionConfig, method: Method) -> int:
    return 1 if method.single_population else evo.islands


def island_capacity(evo: EvolutionConfig, method: Method) -> int:
    """forge-elite's one population holds as many members as all islands together would."""
    return evo.capacity * evo.islands if method.single_population else evo.capacity


def plan_generation(db: dbf.Database, generation: int, evo: EvolutionConfig, method: Method) -> list[ChildPlan]:
    """Plan all K children of ``generation`` from ``db`` (pure; see the module docstring)."""
    plans = []
    for index in range(evo.population):
        rng = rng_for(evo.seed, generation, index)
        ident = individual_id(generation, index)
        seeds = dict(train_seed=int_seed(evo.seed, generation, index, 0), designer_seed=int_seed(evo.seed, generation, index, 1))
        if generation == 0 or db.size() == 0:
            plans.append(ChildPlan(ident, generation, index, "initial", dbf.random_island(db.n_islands, rng), (), None, None, **seeds))
            continue
        operator = "crossover" if rng.random() < evo.crossover_prob else "mutation"
        need = 2 if operator == "crossover" else 1
        island = dbf.sample_island(db, rng, evo.temperature, min_members=need)
        if island is None:  # no island has two members: mutate instead of crossing a parent with itself
            operator, need = "mutation", 1
            island = dbf.sample_island(db, rng, evo.temperature, min_members=1)
        assert island is not None  # db.size() > 0
        parents = dbf.sample_parents(db.islands[island], need, rng, evo.temperature)
        if len(parents) < need:
            operator = "mutation"
        policy = dbf.global_best(db) if method.single_population else dbf.fittest(parents)
        policy_id = policy.id if policy is not None else None
        plans.append(ChildPlan(
            ident, generation, index, operator, island, tuple(p.id for p in parents), policy_id,
            policy_id if method.inherit else None, **seeds,
        ))
    return plans


def select(
    db: dbf.Database, plans: Sequence[ChildPlan], results: Mapping[str, Mapping[str, Any]], evo: EvolutionConfig,
    method: Method,
) -> tuple[dbf.Database, list[dict[str, Any]], dbf.Migration | None]:
    """Offer each child to its island in child order, then maybe migrate (pure given the seed)."""
    generation = plans[0].generation if plans else 0
    cap = island_capacity(evo, method)
    rows = []
    for plan in plans:
        r = results[plan.id]
        accepted, evicted = False, ()
        if r.get("error") is None:
            db, accepted, evicted = dbf.insert(db, plan.island, dbf.Member(plan.id, float(r["fitness"])), cap,
                                               force=generation == 0)
        rows.append({
            "id": plan.id, "island": plan.island, "operator": plan.operator, "fitness": float(r["fitness"]),
            "mean_length": (r.get("evaluation") or {}).get("mean_length"),
            "error": r.get("error"), "accepted": bool(accepted), "evicted": [m.id for m in evicted],
            "reward_parents": list(plan.reward_parents), "policy_parent": plan.policy_parent, "init_from": plan.init_from,
        })
    migration = None
    if db.n_islands > 1:
        rng = rng_for(evo.seed, generation, MIGRATION_KEY)
        if rng.random() < evo.migration_prob:
            db, migration = dbf.migrate(db, rng, cap)
    return db, rows, migration
