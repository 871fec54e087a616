"""The generation loop with the synthetic learner and designer: planning, failures, methods, store."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forge.evolution import database as dbf
from forge.evolution.config import EvolutionConfig, ExecutorConfig, RunConfig
from forge.evolution.loop import Evolution, run_evolution
from forge.evolution.planning import plan_generation, select
from forge.evolution.methods import get_method
from forge.designers.llm_config import LLMConfig
from forge.evolution.state import RunState
from forge.evolution.store import RunStore
from forge.testing.synthetic import TRAINER, SyntheticDesigner

from helpers import InProcessExecutor


def config(method="forge-island", generations=3, population=6, islands=2, capacity=4, seed=0, **evo) -> RunConfig:
    return RunConfig(
        task="cheetah-run", designer="synthetic", trainer=TRAINER,
        evolution=EvolutionConfig(generations=generations, population=population, islands=islands, capacity=capacity,
                                  budget=100, seed=seed, method=method, **evo),
    )


def run(tmp_path: Path, name: str, cfg: RunConfig, designer=None):
    designer = designer or SyntheticDesigner(no_fitness=not cfg.method.show_fitness)
    out = run_evolution(cfg, tmp_path / name, designer=designer, executor=InProcessExecutor())
    return out, designer


def test_generation_zero_plans_initial_children_on_random_islands():
    evo = EvolutionConfig(population=16, islands=4, seed=3)
    plans = plan_generation(dbf.empty_database(4), 0, evo, get_method("forge-island"))
    assert [p.operator for p in plans] == ["initial"] * 16
    assert all(p.init_from is None and p.reward_parents == () for p in plans)
    assert len({p.island for p in plans}) > 1
    assert len({p.train_seed for p in plans}) == 16  # independent seeds per child
    assert plans == plan_generation(dbf.empty_database(4), 0, evo, get_method("forge-island"))  # deterministic


def test_later_plans_pick_parents_from_the_database():
    db = dbf.Database(((dbf.Member("a", 1.0), dbf.Member("b", 2.0)), (dbf.Member("c", 5.0),)))
    evo = EvolutionConfig(population=64, islands=2, seed=1)
    plans = plan_generation(db, 1, evo, get_method("forge-island"))
    ops = {p.operator for p in plans}
    assert ops == {"mutation", "crossover"}
    for p in plans:
        if p.operator == "crossover":  # only island 0 has two members
            assert p.island == 0 and set(p.reward_parents) == {"a", "b"} and p.policy_parent == "b"
        else:
            assert len(p.reward_parents) == 1
            assert p.policy_parent == p.reward_parents[0] == p.init_from
    frac_x = np.mean([p.operator == "crossover" for p in plans])
    assert 0.3 < frac_x < 0.7


def test_crossover_falls_back_to_mutation_when_no_island_has_two_members():
    db = dbf.Database(((dbf.Member("a", 1.0),), ()))
    evo = EvolutionConfig(population=20, islands=2, crossover_prob=1.0)
    plans = plan_generation(db, 2, evo, get_method("forge-island"))
    assert all(p.operator == "mutation" and p.reward_parents == ("a",) for p in plans)


def test_elite_inherits_global_best_and_prior_only_inherits_nothing():
    db = dbf.Database(((dbf.Member("a", 1.0), dbf.Member("b", 0.0), dbf.Member("top", 9.0)),))
    evo = EvolutionConfig(population=12, islands=4, method="forge-elite")
    for p in plan_generation(db, 1, evo, get_method("forge-elite")):
        assert p.init_from == "top" and p.island == 0
    for p in plan_generation(db, 1, evo, get_method("prior-only")):
        assert p.init_from is None and p.policy_parent is not None
    for p in plan_generation(db, 1, evo, get_method("revolve-auto")):
        assert p.init_from is None


def test_select_rejects_failures_and_keeps_database_when_all_fail():
    db = dbf.Database(((dbf.Member("a", 1.0),), (dbf.Member("b", 2.0),)))
    evo = EvolutionConfig(population=4, islands=2, migration_prob=0.0)
    plans = plan_generation(db, 1, evo, get_method("forge-island"))
    results = {p.id: {"fitness": 0.0, "error": "boom"} for p in plans}
    new, rows, mig = select(db, plans, results, evo, get_method("forge-island"))
    assert new == db and mig is None and not any(r["accepted"] for r in rows)


def test_run_writes_the_store_layout(tmp_path):
    out, _ = run(tmp_path, "r", config())
    store = RunStore(out.run_dir)
    for f in ("config.json", "config.yaml", "state.json", "generations.json", "winning_lineage.json"):
        assert (out.run_dir / f).is_file(), f
    assert len(store.individual_ids()) == 18
    d = store.ind("g01-c00")
    for f in ("reward.py", "prompt.json", "response.txt", "rationale.txt", "proposal.json", "lineage.json",
              "metrics.json", "component_stats.json", "result.json", "checkpoint/model.safetensors",
              "checkpoint/checkpoint.json"):
        assert (d / f).is_file(), f
    lineage = store.read_lineage("g01-c00")
    assert set(lineage) >= {"reward_parents", "policy_parent", "init_from"}
    state = store.read_state()
    assert state.status == "finished" and state.generation == 3 and state.finished
    assert state.costs["candidate_env_steps"] == 18 * 100
    assert state.costs["llm_tokens"]["total_tokens"] == 18 * 10
    # state.json holds what RunState reads back, and nothing it drops
    raw = json.loads((out.run_dir / "state.json").read_text())
    assert RunState.from_dict(raw).to_dict() == {k: v for k, v in raw.items() if k != "version"}
    cfg = json.loads((out.run_dir / "config.json").read_text())
    assert cfg["evolution"]["population"] == 6 and cfg["resolved"]["island_capacity"] == 4
    # π* is the best of all successful individuals and its lineage follows the inherited policies
    fits = {i: store.read_result(i)["fitness"] for i in store.individual_ids()}
    assert out.best_id == max(fits, key=fits.get)
    chain = out.winning_lineage
    assert chain[-1] == out.best_id and chain[0].startswith("g00")
    for child, parent in zip(chain[1:], chain[:-1]):
        assert store.read_lineage(child)["init_from"] == parent
    files = sorted((out.run_dir / "winning_lineage").iterdir())
    assert [f.read_text() for f in files] == [store.reward_source(i) for i in chain]
    # inheritance makes this synthetic learner improve over generations
    gens = store.read_generations()
    assert gens[-1]["best_so_far"] > gens[0]["best"]


def test_generation_whose_candidates_all_fail_does_not_stop_the_run(tmp_path):
    out, _ = run(tmp_path, "fail", config(), designer=SyntheticDesigner(fail="mutations"))
    store = RunStore(out.run_dir)
    gens = store.read_generations()
    assert len(gens) == 3
    for g in gens[1:]:
        assert g["failed"] == 6 and g["accepted"] == 0 and g["best"] is None
        for row in g["children"]:
            r = store.read_result(row["id"])
            assert r["fitness"] == 0.0 and "raised" in r["error"] and not r["has_checkpoint"]
    assert gens[2]["database"] == gens[0]["database"] or gens[2]["migration"] or gens[1]["migration"]
    assert out.best_id.startswith("g00")
    assert store.read_state().costs["failed_candidates"] == 12


def test_failed_generation_zero_restarts_from_initial_proposals(tmp_path):
    class FailFirst(SyntheticDesigner):
        calls = 0

        def initial(self, task, n, seed):
            FailFirst.calls += 1
            props = super().initial(task, n, seed)
            if FailFirst.calls == 1:
                for p in props:
                    p.source, p.error = "", "could not produce a valid reward"
            return props

    out, _ = run(tmp_path, "f0", config(generations=2), designer=FailFirst())
    gens = RunStore(out.run_dir).read_generations()
    assert gens[0]["failed"] == 6 and gens[0]["database"] == {"islands": [[], []]}
    assert {r["operator"] for r in gens[1]["children"]} == {"initial"} and gens[1]["accepted"] > 0


def test_nan_fitness_is_a_failure(tmp_path):
    class NanDesigner(SyntheticDesigner):
        def initial(self, task, n, seed):
            props = super().initial(task, n, seed)
            props[0].source += "# synthetic: nan\n"
            return props

    out, _ = run(tmp_path, "nan", config(generations=1), designer=NanDesigner())
    r = RunStore(out.run_dir).read_result("g00-c00")
    assert r["fitness"] == 0.0 and "non-finite" in r["error"]


def test_elite_and_island_give_different_lineages(tmp_path):
    isl, _ = run(tmp_path, "island", config(method="forge-island", generations=4, population=8, islands=4, seed=5))
    eli, _ = run(tmp_path, "elite", config(method="forge-elite", generations=4, population=8, islands=4, seed=5))
    si, se = RunStore(isl.run_dir), RunStore(eli.run_dir)
    inh_i = [si.read_lineage(i)["init_from"] for i in si.individual_ids() if not i.startswith("g00")]
    inh_e = [se.read_lineage(i)["init_from"] for i in se.individual_ids() if not i.startswith("g00")]
    assert inh_i != inh_e
    # elite: within a generation every child inherits the same (global best) policy
    for g in range(1, 4):
        assert len({se.read_lineage(f"g{g:02d}-c{c:02d}")["init_from"] for c in range(8)}) == 1
    assert len(set(inh_i)) > 3  # islands keep several lineages alive
    assert eli.database.n_islands == 1


def test_no_fitness_designer_never_sees_fitness(tmp_path):
    out, designer = run(tmp_path, "nofit", config(method="no-fitness"))
    assert designer.seen and all(p.fitness is None for p in designer.seen)
    store = RunStore(out.run_dir)
    fits = [f"{store.read_result(i)['fitness']:.4f}" for i in store.individual_ids()]
    for i in store.individual_ids():
        prompt = (store.ind(i) / "prompt.json").read_text()
        assert "fitness" not in prompt and not any(f in prompt for f in fits)
    # the island method does show it
    _, d2 = run(tmp_path, "fit", config(method="forge-island"))
    assert all(p.fitness is not None for p in d2.seen)


def test_finished_run_is_not_redone(tmp_path):
    cfg = config(generations=2)
    out, _ = run(tmp_path, "again", cfg)
    store = RunStore(out.run_dir)
    stamp = {i: (store.ind(i) / "result.json").stat().st_mtime_ns for i in store.individual_ids()}

    class NoCalls(SyntheticDesigner):
        def initial(self, *a, **k):
            raise AssertionError("asked the designer again")

        mutate = crossover = initial

    out2 = run_evolution(cfg, out.run_dir, designer=NoCalls(), executor=InProcessExecutor())
    assert out2.best_id == out.best_id
    assert stamp == {i: (store.ind(i) / "result.json").stat().st_mtime_ns for i in store.individual_ids()}


def test_config_validation_messages():
    from forge.errors import ConfigError

    with pytest.raises(ConfigError, match="--prior"):
        RunConfig(task="cheetah-run", designer="mutate")
    with pytest.raises(ConfigError, match="unknown method"):
        EvolutionConfig(method="nope")
    with pytest.raises(ConfigError, match="reward-file"):
        RunConfig(task="cheetah-run", designer="scripted", trainer=TRAINER)
    with pytest.raises(ConfigError, match="must lie in"):
        EvolutionConfig(crossover_prob=1.5)
    # learner and LLM settings given as mappings are checked when the config is made, not when a worker
    # first reads them
    def made(**settings):
        return RunConfig.from_dict({"task": "cheetah-run", "prior": "p", **settings})

    with pytest.raises(ConfigError, match=r"unknown adapt setting\(s\) \['lrr'\]; known: .*'lr'"):
        made(adapt={"lrr": 1e-3})
    with pytest.raises(ConfigError, match="offline_fraction must be in"):
        made(adapt={"offline_fraction": 2.0})
    with pytest.raises(ConfigError, match=r"unknown llm setting\(s\) \['modle'\]"):
        made(llm={"modle": "x"})
    ok = made(adapt_preset="paper", adapt={"lr": 3e-4}, llm={"model": "m"})
    assert ok.adapt.lr == 3e-4 and ok.adapt.batch_size == 1024  # preset, then overrides
    assert ok.llm_config(cache_dir="c").model == "m" and ok.llm_config(cache_dir="c").cache_dir == "c"
    with pytest.raises(ConfigError, match="LLM setting max_in_flight must be a number at least 1"):
        made(llm={"max_in_flight": 0})
    # a custom trainer's own keys become its options; the adapt fields it shares stay typed
    custom = RunConfig.from_dict({"task": "t", "trainer": TRAINER, "adapt": {"work_per_step": 3, "lr": 0.01}})
    assert custom.trainer_options == {"work_per_step": 3} and custom.adapt.lr == 0.01
    assert custom.trainer_settings()["work_per_step"] == 3 and custom.trainer_settings()["preset"] == "cpu"
    assert ok.trainer_settings() is ok.adapt
    # made directly, a config takes typed settings and is never rewritten: None means the defaults
    with pytest.raises(ConfigError, match="RunConfig.adapt must be None or of type AdaptConfig .* RunConfig.from_dict"):
        RunConfig(task="cheetah-run", prior="p", adapt={"lr": 1e-3})
    plain = RunConfig(task="cheetah-run", prior="p", adapt_preset="paper")
    assert plain.adapt is None and plain.llm is None and plain.adapt_config().batch_size == 1024
    assert RunConfig.from_dict(plain.to_dict()).adapt == plain.adapt_config()  # stored in full, read back typed
    with pytest.raises(ConfigError, match="py_modules must be a tuple"):
        ExecutorConfig(py_modules=["a"])


def test_llm_settings_left_unset_come_from_the_environment_that_resolves_them(monkeypatch):
    cfg = RunConfig.from_dict({"task": "cheetah-run", "prior": "p", "llm": {"model": "mine"}})
    assert cfg.llm.temperature is None and cfg.to_dict()["llm"]["temperature"] is None  # stored unresolved
    monkeypatch.setenv("FORGE_LLM_TEMPERATURE", "0.3")
    monkeypatch.setenv("FORGE_LLM_MODEL", "theirs")
    monkeypatch.setenv("FORGE_LLM_BASE_URL", "http://x/v1")
    llm = cfg.llm_config()
    assert (llm.temperature, llm.model, llm.base_url, llm.max_retries) == (0.3, "mine", "http://x/v1", 5)
    monkeypatch.delenv("FORGE_LLM_TEMPERATURE")
    assert cfg.llm_config().temperature == 1.0  # the built-in default


def test_overrides_and_yaml(tmp_path):
    from forge.evolution.settings import resolve_config

    f = tmp_path / "c.yaml"
    f.write_text("task: cheetah-run\ndesigner: synthetic\ntrainer: forge.testing.synthetic:train\n"
                 "evolution:\n  generations: 2\n  population: 3\nadapt:\n  lr: 0.001\n")
    from forge.evolution.settings import load_config_file

    cfg = resolve_config(load_config_file(f), {"evolution.population": 5},
                         ["islands=3", "adapt.batch=64", "executor.timeout_s=9", "temperature=0.5"])
    assert cfg.evolution.generations == 2 and cfg.evolution.population == 5 and cfg.evolution.islands == 3
    assert cfg.evolution.temperature == 0.5 and cfg.executor.timeout_s == 9
    assert cfg.adapt.lr == 0.001 and cfg.trainer_options == {"batch": 64}
    assert RunConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_continuing_a_directory_with_another_config_is_refused(tmp_path):
    from forge.errors import ConfigError

    out, _ = run(tmp_path, "d", config(generations=1))
    with pytest.raises(ConfigError, match="different configuration"):
        run_evolution(config(generations=1, seed=9), out.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor())


def test_a_directory_that_stored_bare_adapt_and_llm_overrides_still_continues(tmp_path):
    cfg = config(generations=1)
    out, _ = run(tmp_path, "old", cfg)
    stored = json.loads((out.run_dir / "config.json").read_text())
    # the older layout: only what the user set, not every resolved field
    stored["adapt"], stored["llm"] = {}, {}
    stored.pop("trainer_options", None)
    (out.run_dir / "config.json").write_text(json.dumps(stored))
    again = run_evolution(cfg, out.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor())
    assert again.generations_done == 1


def test_a_stored_configuration_that_no_longer_validates_says_why(tmp_path):
    from forge.errors import ConfigError

    cfg = config(generations=1)
    out, _ = run(tmp_path, "bad", cfg)
    stored = json.loads((out.run_dir / "config.json").read_text())
    stored["adapt"] = {"offline_fraction": 2.0}
    (out.run_dir / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match=r"configuration is not valid: offline_fraction must be in"):
        run_evolution(cfg, out.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor())


def test_api_key_is_not_written_to_the_run_directory(tmp_path):
    import dataclasses

    cfg = dataclasses.replace(config(generations=1), llm=LLMConfig(api_key="sk-secret", model="m"))
    out = run_evolution(cfg, tmp_path / "k", designer=SyntheticDesigner(), executor=InProcessExecutor())
    text = (out.run_dir / "config.json").read_text() + (out.run_dir / "config.yaml").read_text()
    assert "sk-secret" not in text and '"model": "m"' in text


def test_resume_after_partial_initial_proposals_gives_each_child_its_own_reward(tmp_path):
    cfg = config(generations=1)
    full, _ = run(tmp_path, "full", cfg)
    ref = RunStore(full.run_dir)
    part = tmp_path / "part"
    ev = Evolution(cfg, part, designer=SyntheticDesigner(), executor=InProcessExecutor())
    ev._check()
    # simulate a kill after the first two initial answers were stored
    from forge.evolution.assembly import resolved_config_dict

    ev.store.write_config(resolved_config_dict(cfg))
    state = RunState.initial(2, cfg.evolution.seed)
    plans = plan_generation(dbf.empty_database(2), 0, cfg.evolution, cfg.method)
    state.plans = plans
    ev._t0, ev._wall_before, ev._pretrain_steps = 0.0, 0.0, 0
    ev.store.write_state(state)
    from forge.evolution.planning import INITIAL_KEY, int_seed

    props = SyntheticDesigner().initial(None, 6, seed=int_seed(0, 0, INITIAL_KEY))
    for p, prop in zip(plans[:2], props[:2]):
        ev.store.write_proposal(p.id, prop, p.to_dict())
    out = run_evolution(cfg, part, designer=SyntheticDesigner(), executor=InProcessExecutor())
    store = RunStore(out.run_dir)
    assert [store.reward_source(i) for i in store.individual_ids()] == [ref.reward_source(i) for i in ref.individual_ids()]
    assert out.best_fitness == full.best_fitness


def test_a_trainer_stored_under_its_earlier_name_is_found_where_it_moved():
    from forge.execution.jobs import resolve_callable
    from forge.testing import synthetic

    assert resolve_callable("forge.execution.synthetic:train") is synthetic.train
    assert resolve_callable(TRAINER) is synthetic.train
