"""Studies over a run: reward replay (forward / shuffle / skip), best-reward retraining, and continuing
a finished run to more generations (post-peak). Synthetic learner: the chain mechanics are under test."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from forge.errors import ConfigError
from forge.evolution.resume import resume_run
from forge.evolution.store import RunStore
from forge.testing import synthetic
from forge.studies import replay, replay_chains, retrain_best, winning_sequence
from forge.studies.chains import stage_seed

from helpers import InProcessExecutor

SEQ = [("g00-c01", "A"), ("g01-c02", "B"), ("g02-c00", "C")]


def test_replay_chains_hold_the_total_budget():
    chains = {c.name: c for c in replay_chains(SEQ, 100, ["forward", "shuffle", "skip"], [0, 1], "forge-sf")}
    fwd = chains["forward-seed-0"]
    assert [s.reward_id for s in fwd.stages] == ["g00-c01", "g01-c02", "g02-c00"] and [s.budget for s in fwd.stages] == [100] * 3
    skip = chains["skip-i0_2-seed-1"]  # a short sequence keeps its first and last reward
    assert [(s.reward_id, s.budget) for s in skip.stages] == [("g00-c01", 150), ("g02-c00", 150)]
    for seed in (0, 1):
        shuffled = chains[f"shuffle-seed-{seed}"]
        assert sorted(s.reward_id for s in shuffled.stages) == sorted(i for i, _ in SEQ)
        assert [s.reward_id for s in shuffled.stages] != [i for i, _ in SEQ]  # never the evolved order
        assert sum(s.budget for s in shuffled.stages) == 300
    seven = [(f"g{i:02d}-c00", f"R{i}") for i in range(7)]
    (paper,) = replay_chains(seven, 500, ["skip"], [0], "forge-sf")  # the paper's r0 -> r3 -> r6
    assert [s.reward_id for s in paper.stages] == ["g00-c00", "g03-c00", "g06-c00"]
    assert [s.budget for s in paper.stages] == [1166, 1166, 1168]
    (only,) = replay_chains(SEQ, 100, ["skip"], [0], "forge-sf", indices=[2])
    assert [(s.reward_id, s.budget) for s in only.stages] == [("g02-c00", 300)] and only.name == "skip-i2-seed-0"
    with pytest.raises(ConfigError, match="indices"):
        replay_chains(SEQ, 100, ["skip"], [0], "forge-sf", indices=[5])
    with pytest.raises(ConfigError, match="unknown replay mode"):
        replay_chains(SEQ, 100, ["backward"], [0], "forge-sf")


def _by_hand(stages, seed):
    """What the chain must compute: each stage continues the previous stage's checkpoint."""
    init, fitness = None, []
    for k, (source, budget) in enumerate(stages):
        r = synthetic.train(None, source, init, budget, {}, seed=stage_seed(seed, k))
        init, fitness = r.checkpoint, fitness + [r.fitness]
    return fitness


def test_replay_trains_the_winning_sequence_and_resumes_stage_by_stage(finished_run, tmp_path):
    out = finished_run
    seq = winning_sequence(out.run_dir)
    assert seq[-1][0] == out.best_id and len(seq) >= 2
    budget = RunStore(out.run_dir).read_config()["evolution"]["budget"]
    trained = []
    summary = replay(out.run_dir, ["forward", "skip"], [0, 1], executor=InProcessExecutor(),
                     on_stage=lambda c, k, r: trained.append((c.name, k)))
    assert len(trained) == 2 * len(seq) + 2 * 2  # a short sequence's skip trains its first and last reward
    fwd = summary["chains"]["forward-seed-1"]
    expected = _by_hand([(src, budget) for _, src in seq], 1)
    assert [s["fitness"] for s in fwd["stages"]] == pytest.approx(expected)
    skip_name = next(n for n in summary["chains"] if n.startswith("skip") and n.endswith("seed-0"))
    skip = summary["chains"][skip_name]
    assert skip["total_env_steps"] == budget * len(seq) == fwd["total_env_steps"]
    assert len(summary["groups"]) == 2 and len(summary["groups"]["forward"]["scores"]) == 2
    # a killed study: the last stage of one chain is lost; resuming trains that stage only
    last = RunStore(tmp_path / "run" / "studies" / "replay" / "forward-seed-0").ind(f"s{len(seq) - 1:02d}")
    (last / "result.json").unlink()
    trained.clear()
    again = replay(out.run_dir, ["forward", "skip"], [0, 1], executor=InProcessExecutor(),
                   on_stage=lambda c, k, r: trained.append((c.name, k)))
    assert trained == [("forward-seed-0", len(seq) - 1)]
    assert again["chains"] == summary["chains"]
    # another mode later adds to the same summary
    more = replay(out.run_dir, ["shuffle"], [0], executor=InProcessExecutor())
    assert {"forward", "shuffle"} <= set(more["groups"]) and len(more["groups"]) == 3


def test_retrain_best_per_budget(finished_run):
    out = finished_run
    summary = retrain_best(out.run_dir, [10, 40], "scratch", [0, 1, 2], executor=InProcessExecutor())
    assert summary["reward"] == out.best_id
    assert set(summary["groups"]) == {"scratch-10", "scratch-40"}
    chain = summary["chains"]["scratch-40-seed-2"]
    assert chain["learner"] == "sb3-sac" and chain["stages"][0]["budget"] == 40
    src = RunStore(out.run_dir).reward_source(out.best_id)
    assert chain["final_fitness"] == pytest.approx(_by_hand([(src, 40)], 2)[0])
    with pytest.raises(ConfigError, match="prior or scratch"):
        retrain_best(out.run_dir, [10], "pretrained", [0], executor=InProcessExecutor())


def test_extending_a_finished_run_equals_running_longer_from_the_start(tmp_path):
    from forge.evolution.config import EvolutionConfig, RunConfig
    from forge.evolution.loop import run_evolution
    from forge.testing.synthetic import TRAINER, SyntheticDesigner

    def cfg(generations):
        return RunConfig(task="cheetah-run", designer="synthetic", trainer=TRAINER,
                         evolution=EvolutionConfig(generations=generations, population=4, islands=2, budget=10, seed=5))

    run_evolution(cfg(4), tmp_path / "long", designer=SyntheticDesigner(), executor=InProcessExecutor())
    run_evolution(cfg(2), tmp_path / "short", designer=SyntheticDesigner(), executor=InProcessExecutor())
    resume_run(tmp_path / "short", designer=SyntheticDesigner(), executor=InProcessExecutor(), generations=4)
    long, short = RunStore(tmp_path / "long"), RunStore(tmp_path / "short")
    assert short.read_config()["evolution"]["generations"] == 4
    assert [g["best"] for g in short.read_generations()] == [g["best"] for g in long.read_generations()]
    assert {i: short.read_result(i)["fitness"] for i in short.finished_ids()} == \
        {i: long.read_result(i)["fitness"] for i in long.finished_ids()}
    with pytest.raises(ConfigError, match="at least"):
        resume_run(tmp_path / "short", designer=SyntheticDesigner(), executor=InProcessExecutor(), generations=3)


def test_cli_replay_and_retrain(tmp_path):
    from forge.cli import build_app

    run = tmp_path / "run"
    args = ["evolve", "--task", "cheetah-run", "--designer", "synthetic", "--generations", "2", "--population", "3",
            "--budget", "20", "--set", "trainer=forge.testing.synthetic:train", "--out", str(run)]
    assert CliRunner().invoke(build_app(), args).exit_code == 0
    r = CliRunner().invoke(build_app(), ["replay", str(run), "--mode", "forward,skip", "--seeds", "0-1"])
    assert r.exit_code == 0, r.output
    assert "forward" in r.output and (run / "studies" / "replay" / "summary.json").is_file()
    r = CliRunner().invoke(build_app(), ["retrain-best", str(run), "--budgets", "30", "--init", "scratch", "--seeds", "0"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(build_app(), ["replay", str(run), "--indices", "9"])
    assert r.exit_code == 2 and "--indices" in r.output
    r = CliRunner().invoke(build_app(), ["resume", str(run), "--generations", "3"])
    assert r.exit_code == 0, r.output
    assert len(RunStore(run).read_generations()) == 3


def test_shuffled_orders_are_permutations_other_than_the_evolved_one():
    from forge.studies.replay import shuffled_order

    orders = [shuffled_order(3, seed) for seed in range(60)]
    assert all(sorted(o) == [0, 1, 2] and o != [0, 1, 2] for o in orders)
    assert len({tuple(o) for o in orders}) == 5  # every other order of three occurs
    assert shuffled_order(3, 1) == shuffled_order(3, 1) and shuffled_order(1, 0) == [0]
