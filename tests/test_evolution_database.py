"""The island database rules on hand-made populations, edge cases included."""

from __future__ import annotations

import numpy as np
import pytest

from forge.evolution import database as dbf
from forge.evolution.database import Database, Member


def M(i: str, f: float) -> Member:
    return Member(i, f)


def make(*islands: list[tuple[str, float]]) -> Database:
    return Database(tuple(tuple(M(i, f) for i, f in isl) for isl in islands))


def test_softmax_matches_formula_and_ties_are_equal():
    p = dbf.softmax([1.0, 2.0, 3.0], 1.0)
    e = np.exp([1.0, 2.0, 3.0])
    np.testing.assert_allclose(p, e / e.sum())
    np.testing.assert_allclose(dbf.softmax([5.0, 5.0, 5.0], 0.3), [1 / 3] * 3)
    # temperature sharpens: low T puts almost all mass on the best
    assert dbf.softmax([0.0, 1.0], 0.01)[1] > 0.999
    # huge values do not overflow
    assert np.isfinite(dbf.softmax([1e6, 1e6 + 1], 1.0)).all()
    with pytest.raises(ValueError):
        dbf.softmax([1.0], 0.0)


def test_island_probabilities_use_island_means_and_skip_small_islands():
    db = make([("a", 1.0), ("b", 3.0)], [("c", 0.0)], [])
    probs = dbf.island_probabilities(db, temperature=1.0, min_members=1)
    assert set(probs) == {0, 1}
    want = dbf.softmax([2.0, 0.0], 1.0)
    assert probs[0] == pytest.approx(want[0]) and probs[1] == pytest.approx(want[1])
    # crossover needs two members: only island 0 qualifies
    assert dbf.island_probabilities(db, 1.0, min_members=2) == {0: pytest.approx(1.0)}


def test_sample_island_frequencies_follow_softmax():
    db = make([("a", 0.0)], [("b", 1.0)])
    rng = np.random.default_rng(0)
    picks = [dbf.sample_island(db, rng, 1.0) for _ in range(4000)]
    frac = np.mean(np.array(picks) == 1)
    assert frac == pytest.approx(dbf.softmax([0.0, 1.0], 1.0)[1], abs=0.03)


def test_sample_island_on_empty_database_is_none():
    db = dbf.empty_database(3)
    assert dbf.sample_island(db, np.random.default_rng(0), 1.0) is None
    assert dbf.sample_island(make([("a", 1.0)], []), np.random.default_rng(0), 1.0, min_members=2) is None


def test_sample_parents_without_replacement_and_weighted():
    island = (M("a", 0.0), M("b", 1.0), M("c", 2.0))
    rng = np.random.default_rng(1)
    for _ in range(200):
        got = dbf.sample_parents(island, 2, rng, 1.0)
        assert len(got) == 2 and got[0].id != got[1].id
    firsts = [dbf.sample_parents(island, 1, rng, 1.0)[0].id for _ in range(6000)]
    p = dbf.softmax([0.0, 1.0, 2.0], 1.0)
    for name, want in zip("abc", p):
        assert firsts.count(name) / len(firsts) == pytest.approx(want, abs=0.03)


def test_fewer_members_than_parents_needed_gives_all_members():
    island = (M("a", 1.0),)
    got = dbf.sample_parents(island, 2, np.random.default_rng(0), 1.0)
    assert [m.id for m in got] == ["a"]
    assert dbf.sample_parents((), 2, np.random.default_rng(0), 1.0) == []


def test_fittest_breaks_ties_by_first_sampled():
    assert dbf.fittest([M("x", 1.0), M("y", 2.0), M("z", 2.0)]).id == "y"
    assert dbf.fittest([]) is None
    db = make([("a", 1.0)], [("b", 5.0), ("c", 5.0)])
    assert dbf.global_best(db).id == "b"


def test_accept_at_or_above_mean_and_reject_below():
    db = make([("a", 1.0), ("b", 3.0)])  # mean 2
    db2, ok, ev = dbf.insert(db, 0, M("eq", 2.0), capacity=8)
    assert ok and ev == () and [m.id for m in db2.islands[0]] == ["a", "b", "eq"]
    db3, ok, _ = dbf.insert(db, 0, M("lo", 1.999), capacity=8)
    assert not ok and db3 is db
    # an empty island accepts anything
    _, ok, _ = dbf.insert(dbf.empty_database(1), 0, M("x", -100.0), capacity=8)
    assert ok


def test_force_accepts_below_mean_generation_zero():
    db = make([("a", 10.0)])
    db2, ok, _ = dbf.insert(db, 0, M("low", -1.0), capacity=8, force=True)
    assert ok and len(db2.islands[0]) == 2


def test_capacity_evicts_lowest_and_oldest_on_ties():
    db = make([("a", 1.0), ("b", 1.0), ("c", 2.0)])
    db2, ok, ev = dbf.insert(db, 0, M("d", 2.0), capacity=3)
    assert ok and [m.id for m in ev] == ["a"]
    assert [m.id for m in db2.islands[0]] == ["b", "c", "d"]
    # all equal: the newcomer is never the one evicted
    db = make([("a", 1.0), ("b", 1.0)])
    db2, ok, ev = dbf.insert(db, 0, M("new", 1.0), capacity=2)
    assert ok and [m.id for m in ev] == ["a"] and db2.islands[0][-1].id == "new"


def test_insert_leaves_input_unchanged():
    db = make([("a", 1.0)], [])
    before = db.to_dict()
    dbf.insert(db, 1, M("b", 0.0), capacity=1)
    assert db.to_dict() == before


def test_migration_resets_weaker_half_and_seeds_from_stronger():
    db = make(
        [("a1", 1.0), ("a2", 0.5)],  # best 1.0
        [("b1", 9.0), ("b2", 8.0)],  # best 9.0 (strong)
        [("c1", 0.0), ("c2", -1.0), ("c3", -2.0)],  # best 0.0 (weakest)
        [("d1", 5.0)],  # best 5.0 (strong)
    )
    new, mig = dbf.migrate(db, np.random.default_rng(3))
    assert mig.reset == (0, 2)
    for w in (0, 2):
        ids = [m.id for m in new.islands[w]]
        assert len(ids) == 2
        assert ids[0] == {0: "a1", 2: "c1"}[w]  # kept only its best
        assert ids[1] in ("b1", "d1")  # one migrant: the best of a stronger island
    assert new.islands[1] == db.islands[1] and new.islands[3] == db.islands[3]  # donors keep theirs
    assert {m[0] for m in mig.moves} <= {1, 3}


def test_migration_with_empty_islands_and_single_island():
    db = make([("a", 2.0)], [], [("b", 1.0)], [])
    new, mig = dbf.migrate(db, np.random.default_rng(0))
    assert set(mig.reset) == {1, 3}  # empty islands are the weakest
    assert [m.id for m in new.islands[1]] in (["a"], ["b"])
    assert [m.id for m in new.islands[3]] in (["a"], ["b"])
    one = make([("a", 1.0)])
    assert dbf.migrate(one, np.random.default_rng(0))[0] is one
    empty = dbf.empty_database(4)
    assert dbf.migrate(empty, np.random.default_rng(0))[0] == empty


def test_migration_respects_capacity_one():
    db = make([("a", 1.0)], [("b", 2.0)])
    new, _ = dbf.migrate(db, np.random.default_rng(0), capacity=1)
    assert [m.id for m in new.islands[0]] == ["b"]


def test_ranking_ties_broken_by_index():
    db = make([("a", 1.0)], [("b", 1.0)])
    assert dbf.rank_islands(db) == [0, 1]


def test_database_round_trips_through_json():
    db = make([("a", 1.5)], [], [("b", -2.0), ("c", 0.25)])
    assert Database.from_dict(db.to_dict()) == db
