"""forge experiment: the grid, its cells as run directories, failures, Ray cells (a killed or stopped
experiment as a process: tests/test_experiment_interrupted.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from forge.errors import ConfigError
from forge.evolution.store import RunStore
from forge.experiment import ExperimentIncomplete, ExperimentSpec, ExperimentStore, cell_states, run_experiment
from forge.experiment.results import collect, cost_rows, final_scores, generation_curves
from forge.experiment.spec import parse_seeds, parse_variants, split_label

from helpers import TINY_EXPERIMENT as TINY
from helpers import experiment_snapshot as _snapshot


def spec(**kw) -> ExperimentSpec:
    base = dict(task="cheetah-run", methods=("forge-island", "r10=revolve-auto"), seeds=(0, 1), settings=TINY)
    base.update(kw)
    return ExperimentSpec(**base)


# ---------------------------------------------------------------- the grid


def test_cells_paths_and_per_label_settings():
    s = spec(settings=(*TINY, "r10:budget=500"), variants={"default": (), "wide": ("islands=3",)})
    cells = s.cells()
    assert [c.path for c in cells][:3] == ["forge-island/default/seed-0", "forge-island/default/seed-1",
                                          "forge-island/wide/seed-0"]
    assert len(cells) == 2 * 2 * 2
    r10 = next(c for c in cells if c.label == "r10" and c.variant == "wide")
    cfg = s.run_config(r10)
    assert (cfg.evolution.method, cfg.evolution.budget, cfg.evolution.islands, cfg.evolution.seed) == ("revolve-auto", 500, 3, 0)
    island = s.run_config(cells[0])
    assert (island.evolution.method, island.evolution.budget, island.evolution.islands) == ("forge-island", 50, 2)


def test_spec_parsing_helpers():
    assert parse_seeds("0,2-4") == [0, 2, 3, 4]
    assert parse_seeds(7) == [7]
    assert split_label("revolve-auto:budget=5") == ("revolve-auto", "budget=5")
    assert split_label("adapt.lr=1e-3") == (None, "adapt.lr=1e-3")
    assert split_label("llm.base_url=http://h:1") == (None, "llm.base_url=http://h:1")
    assert parse_variants(["lo:adapt.lr=1e-4", "lo:budget=9", "hi:adapt.lr=1e-2"]) == {
        "lo": ("adapt.lr=1e-4", "budget=9"), "hi": ("adapt.lr=1e-2",)}


@pytest.mark.parametrize("kw, message", [
    ({"methods": ("forge-island", "forge-island")}, "labels repeat"),
    ({"methods": ("nonsense",)}, "unknown method"),
    ({"seeds": (1, 1)}, "seeds repeat"),
    ({"settings": ("nolabel:budget=3",)}, "not one of"),
    ({"variants": {"a/b": ()}}, "names a folder"),
])
def test_spec_errors_name_the_fix(kw, message):
    with pytest.raises(ConfigError, match=message):
        spec(**kw)


def test_cells_on_ray_refuse_candidates_on_ray_inside(tmp_path):
    with pytest.raises(ConfigError, match="use one or the other"):
        run_experiment(spec(cell_workers=2, settings=(*TINY, "executor.kind=ray")), tmp_path / "E")


def test_a_bad_setting_fails_before_any_cell_runs(tmp_path):
    with pytest.raises(ConfigError, match="cell forge-island/default/seed-0.*no_such_key"):
        run_experiment(spec(settings=(*TINY, "no_such_key=1")), tmp_path / "E")
    assert not any((tmp_path / "E").glob("*/*/seed-*/state.json"))


def test_yaml_spec_round_trip(tmp_path):
    f = tmp_path / "exp.yaml"
    f.write_text("task: cheetah-run\nmethods: [forge-island, r10=revolve-auto]\nseeds: 0-2\n"
                 "settings: [budget=50]\nvariants:\n  default: []\n  lr: [adapt.lr=0.001]\n")
    s = ExperimentSpec.from_yaml(f)
    assert s.seeds == (0, 1, 2) and s.variants == {"default": (), "lr": ("adapt.lr=0.001",)}
    assert ExperimentSpec.from_dict(s.to_dict()) == s


def test_methods_with_a_spec_file_run_part_of_its_grid(tmp_path):
    """``--methods`` with ``--spec``: a bare label picks the file's entry, and its settings for the
    labels left out go with them; the cells are those the whole file would run."""
    f = tmp_path / "exp.yaml"
    f.write_text("task: cheetah-run\nmethods: [forge-island, r10=revolve-auto, human=revolve-auto]\nseeds: 0-1\n"
                 f"settings: [{', '.join(TINY)}, r10:budget=500, human:budget=90, human:population=1]\n"
                 "variants:\n  default: []\n  wide: [r10:islands=3, islands=3]\n")
    whole = ExperimentSpec.from_yaml(f)
    part = ExperimentSpec.from_yaml(f, methods=["human", "forge-island"])
    assert part.methods == ("human=revolve-auto", "forge-island")
    assert not any(i.startswith("r10:") for i in part.settings) and part.variants["wide"] == ("islands=3",)
    for cell in part.cells():  # the same configurations as in the whole grid
        assert part.run_config(cell).to_dict() == whole.run_config(cell).to_dict()
    assert part.run_config(part.cells()[0]).evolution.budget == 90
    grown = ExperimentSpec.from_yaml(f, methods=["r100=revolve-auto"])  # a method the file lacks is new
    assert grown.methods == ("r100=revolve-auto",) and grown.settings == tuple(TINY)
    f.write_text(f.read_text().replace("human:population=1", "humna:population=1"))
    with pytest.raises(ConfigError, match="humna"):  # a typo stays an error
        ExperimentSpec.from_yaml(f, methods=["human"])


def test_the_replication_spec_builds_and_runs_in_pieces():
    """benchmarks/replication/cheetah-cpu.yaml: every cell builds, and the pieces its header lists
    (``--methods`` subsets) configure each cell as the whole file does."""
    repo = Path(__file__).resolve().parents[1]
    path = repo / "benchmarks" / "replication" / "cheetah-cpu.yaml"
    whole = ExperimentSpec.from_yaml(path, prior=str(repo / "src" / "forge" / "data" / "priors" / "cheetah-quickstart-v2"))
    configs = whole.check()
    assert len(configs) == 7 * 3
    human, ten = configs["human/default/seed-0"], configs["revolve-10x/default/seed-2"]
    assert (human.evolution.budget, human.evolution.population, human.designer) == (90000, 1, "scripted")
    assert (ten.evolution.budget, ten.evolution.method) == (50000, "revolve-auto")
    island = configs["forge-island/default/seed-1"]
    assert (island.evolution.budget, island.adapt.actor_delay, island.adapt.batch_size) == (5000, 2, 256)
    pieces = [line.split("--methods ")[1].split()[0] for line in path.read_text().splitlines() if "--methods " in line]
    assert sorted(m for piece in pieces for m in piece.split(",")) == sorted(whole.labels())
    for piece in pieces:
        cut = ExperimentSpec.from_yaml(path, prior=whole.prior, methods=piece.split(","))
        for cell in cut.cells():
            assert cut.run_config(cell).to_dict() == configs[cell.path].to_dict(), cell.path


# ---------------------------------------------------------------- running


def test_experiment_runs_every_cell_as_a_run_directory_and_aggregates(tmp_path):
    root = tmp_path / "E"
    states = run_experiment(spec(settings=(*TINY, "r10:budget=500")), root)
    assert [s.status for s in states] == ["finished"] * 4
    for s in states:
        run = RunStore(root / s.cell.path)
        assert run.read_state().status == "finished" and len(run.read_generations()) == 2
    _, results = collect(root)
    scores = final_scores(results)
    assert set(scores) == {"forge-island", "r10"} and all(len(v) == 2 for v in scores.values())
    for r in results:  # the score is the run's own best
        assert r.final == pytest.approx(RunStore(root / r.cell.path).best()[1])
    curves = generation_curves(results)
    assert curves["r10"].shape == (2, 2) and (curves["r10"][:, 1] >= curves["r10"][:, 0]).all()
    costs = {row["group"]: row for row in cost_rows(results)}
    assert costs["r10"]["candidate_env_steps"] == 2 * 3 * 500  # generations x population x budget
    assert costs["forge-island"]["candidate_env_steps"] == 2 * 3 * 50
    # a cell that has not finished is left out of the statistics (its best so far would score too low)
    from forge.io import atomic_write_json, read_json
    from forge.report.experiment_html import analyse

    state_path = root / "r10" / "default" / "seed-1" / "state.json"
    saved = read_json(state_path)
    atomic_write_json(state_path, {**saved, "status": "interrupted"})
    partial = analyse(root, reps=200)
    assert len(partial["scores"]["r10"]) == 1 and len(partial["scores"]["forge-island"]) == 2
    assert {r.cell.path for r in partial["every"]} >= {"r10/default/seed-1"}
    atomic_write_json(state_path, saved)
    # a second start of the same grid redoes nothing; another grid in the same place is refused
    before = {s.cell.path: (root / s.cell.path / "state.json").stat().st_mtime_ns for s in states}
    run_experiment(spec(settings=(*TINY, "r10:budget=500")), root)
    assert before == {s.cell.path: (root / s.cell.path / "state.json").stat().st_mtime_ns for s in states}
    with pytest.raises(ConfigError, match="another experiment"):
        run_experiment(spec(seeds=(5,)), root)


def test_a_failing_cell_is_recorded_and_the_others_finish(tmp_path, monkeypatch):
    root = tmp_path / "E"
    import forge.evolution.loop as loop

    real = loop.run_evolution

    def crashes_in_one_cell(config, run_dir, **kw):  # what a lost node or a bug does to one cell's run
        if config.evolution.method == "prior-only":
            raise RuntimeError("the node running this cell went away")
        return real(config, run_dir, **kw)

    monkeypatch.setattr(loop, "run_evolution", crashes_in_one_cell)
    both = spec(methods=("revolve-auto", "prior-only"), seeds=(0,),
                settings=(TINY[0], *TINY[2:], "trainer=forge.testing.synthetic:train"))
    with pytest.raises(ExperimentIncomplete, match="prior-only/default/seed-0"):
        run_experiment(both, root)
    by = {s.cell.path: s for s in cell_states(root)}
    assert by["revolve-auto/default/seed-0"].status == "finished"
    assert by["prior-only/default/seed-0"].status == "failed"
    assert "went away" in json.loads((root / "cells.json").read_text())["failed"]["prior-only/default/seed-0"]


def test_a_cell_that_cannot_start_stops_the_experiment_before_any_cell_runs(tmp_path):
    """A missing prior (or a damaged one, a prior of another body, a bad reward file) is found for every
    cell before the first one trains: one sentence naming the cell, nothing run."""
    root = tmp_path / "E"
    bad = spec(methods=("revolve-auto", "prior-only"), seeds=(0,), prior=str(tmp_path / "missing-prior"),
               settings=(TINY[0], *TINY[2:], "revolve-auto:trainer=forge.testing.synthetic:train"))
    with pytest.raises(ConfigError, match="cell prior-only/default/seed-0: prior .* does not exist"):
        run_experiment(bad, root)
    assert not (root / "revolve-auto").exists()


def test_cells_as_ray_tasks_give_the_serial_result(tmp_path):
    pytest.importorskip("ray")
    serial = run_experiment(spec(), tmp_path / "serial")
    on_ray = run_experiment(spec(cell_workers=2), tmp_path / "ray")
    assert [s.status for s in on_ray] == ["finished"] * 4
    assert _snapshot(tmp_path / "ray") == _snapshot(tmp_path / "serial")
    assert [s.best for s in on_ray] == [s.best for s in serial]


def test_cli_experiment_status_and_report(tmp_path):
    from forge.cli import build_app

    root = tmp_path / "E"
    args = ["experiment", "--task", "cheetah-run", "--methods", "forge-island,prior-only", "--seeds", "0-1",
            "--designer", "synthetic", "--out", str(root)]
    for item in TINY[1:]:
        args += ["--set", item]
    result = CliRunner().invoke(build_app(), args)
    assert result.exit_code == 0, result.output
    assert (root / "report.html").is_file() and (root / "figures" / "generations.svg").is_file()
    status = CliRunner().invoke(build_app(), ["experiment", "status", str(root)])
    assert status.exit_code == 0 and "4/4 cells finished" in status.output
    missing = CliRunner().invoke(build_app(), ["experiment", "status", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and "not an experiment directory" in missing.output
    again = CliRunner().invoke(build_app(), ["report", str(root)])
    assert again.exit_code == 0 and "report.html" in again.output
    assert ExperimentStore(root).read_spec().seeds == (0, 1)


@pytest.mark.slow  # 35 s; test_cli_experiment_status_and_report keeps an experiment's report in the default suite
def test_report_pools_several_experiments_of_one_task(tmp_path):
    """A grid grown later (another method, more seeds) reports as one page; unlike runs are refused."""
    from forge.cli import build_app
    from forge.errors import ForgeError
    from forge.report.experiment_html import analyse, build_experiment_report

    run_experiment(spec(methods=("forge-island",), seeds=(0, 1)), tmp_path / "E1")
    run_experiment(spec(methods=("forge-island", "r10=revolve-auto"), seeds=(2,)), tmp_path / "E2")
    build_experiment_report(tmp_path / "E1", reps=50)
    own = (tmp_path / "E1" / "report.html").read_bytes()
    pooled = analyse([tmp_path / "E1", tmp_path / "E2"], reps=200)
    alone = {root: collect(tmp_path / root)[1] for root in ("E1", "E2")}
    island = [r.final for r in alone["E1"]] + [r.final for r in alone["E2"] if r.group == "forge-island"]
    assert pooled["scores"]["forge-island"].tolist() == pytest.approx(island)  # seeds 0, 1 then 2
    assert len(pooled["scores"]["r10"]) == 1
    assert pooled["estimates"]["forge-island"]["mean"].value == pytest.approx(sum(island) / 3)

    page = tmp_path / "pages" / "cheetah.html"
    result = CliRunner().invoke(build_app(), ["report", str(tmp_path / "E1"), str(tmp_path / "E2"), "--out", str(page)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "pages" / "cheetah-figures" / "generations.svg").is_file()
    numbers = json.loads((tmp_path / "pages" / "cheetah-analysis.json").read_text())
    assert len(numbers["cells"]) == 4 and "E2/r10/default/seed-2" in numbers["cells"]
    html = page.read_text()
    for href in ("../E1/forge-island/default/seed-1/report.html", "../E2/r10/default/seed-2/report.html",
                 "cheetah-figures/profile.svg"):
        assert f"href='{href}'" in html and (page.parent / href).is_file(), href
    assert (tmp_path / "E1" / "report.html").read_bytes() == own  # the experiments' own pages are untouched

    no_out = CliRunner().invoke(build_app(), ["report", str(tmp_path / "E1"), str(tmp_path / "E2")])
    assert no_out.exit_code == 2 and "--out" in no_out.output
    with pytest.raises(ForgeError, match="forge-island seed 0 is in two"):
        analyse([tmp_path / "E1", tmp_path / "E1"], reps=50)
    run_experiment(spec(methods=("forge-island",), seeds=(3,), settings=(*TINY, "budget=60")), tmp_path / "E3")
    with pytest.raises(ForgeError, match=r"forge-island is configured differently .*\(evolution\.budget\)"):
        analyse([tmp_path / "E1", tmp_path / "E3"], reps=50)
    run_experiment(spec(task="humanoid-locomotion", methods=("forge-island",), seeds=(5,)), tmp_path / "E4")
    with pytest.raises(ForgeError, match="different tasks"):
        analyse([tmp_path / "E1", tmp_path / "E4"], reps=50)
    lone = CliRunner().invoke(build_app(), ["report", str(tmp_path / "E1"),
                                            str(tmp_path / "E1" / "forge-island" / "default" / "seed-0"), "--out", str(page)])
    assert lone.exit_code == 2 and "is not one" in lone.output


def test_real_learners_in_an_experiment_and_the_studies_over_its_cell(tmp_path):
    """The same commands with the real parts: a tiny cheetah prior, the FORGE learner and SB3 SAC."""
    from forge.cli import build_app

    prior = tmp_path / "prior"
    tiny = ["--set", "threads=1", "--set", "cov_samples=500", "--set", "batch_size=64", "--quiet"]
    r = CliRunner().invoke(build_app(), ["pretrain", "--embodiment", "cheetah", "--preset", "cpu", "--explore-steps",
                                         "600", "--train-steps", "30", "--out", str(prior), *tiny])
    assert r.exit_code == 0, r.output
    root = tmp_path / "E"
    args = ["experiment", "--task", "cheetah-run", "--prior", str(prior), "--methods", "forge-island,revolve-auto",
            "--seeds", "0", "--generations", "2", "--population", "2", "--budget", "120", "--out", str(root)]
    for item in ("islands=1", "adapt.eval_episodes=1", "adapt.relabel_size=500", "adapt.batch_size=64",
                 "adapt.sac_hidden=32", "adapt.sac_batch_size=32", "adapt.torch_threads=1"):
        args += ["--set", item]
    r = CliRunner().invoke(build_app(), args)
    assert r.exit_code == 0, r.output
    costs = {row["group"]: row for row in cost_rows(collect(root)[1])}
    assert costs["forge-island"]["pretraining_env_steps"] == 600 and costs["revolve-auto"]["pretraining_env_steps"] == 0
    assert costs["forge-island"]["candidate_env_steps"] == 4 * 120
    cell = root / "forge-island" / "default" / "seed-0"
    r = CliRunner().invoke(build_app(), ["replay", str(cell), "--mode", "forward,skip", "--seeds", "0"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(build_app(), ["retrain-best", str(cell), "--budgets", "100", "--init", "prior", "--seeds", "0"])
    assert r.exit_code == 0, r.output
    replay_summary = json.loads((cell / "studies" / "replay" / "summary.json").read_text())
    assert all(c["final_fitness"] is not None for c in replay_summary["chains"].values())
    retrain = json.loads((cell / "studies" / "retrain-best" / "summary.json").read_text())
    (chain,) = retrain["chains"].values()
    assert chain["learner"] == "forge-sf" and chain["stages"][0]["error"] is None
    from forge.adapt.checkpoint import Checkpoint

    stage = cell / "studies" / "retrain-best" / "prior-100-seed-0" / "individuals" / "s00" / "checkpoint"
    assert Checkpoint.load(stage).kind == "forge-sf"


def test_a_crash_inside_one_cell_is_recorded_and_the_grid_goes_on(tmp_path, monkeypatch):
    import forge.experiment.runner as runner

    real = runner.run_cell

    def flaky(spec_, cell, root, **kw):
        if cell.path == "forge-island/default/seed-1":
            raise RuntimeError("the local Ray node missed its heartbeats")
        return real(spec_, cell, root, **kw)

    monkeypatch.setattr(runner, "run_cell", flaky)
    with pytest.raises(ExperimentIncomplete, match="1 of 4 cells"):
        run_experiment(spec(), tmp_path / "E")
    by = {s.cell.path: s for s in cell_states(tmp_path / "E")}
    assert by["forge-island/default/seed-1"].status == "failed" and "heartbeats" in by["forge-island/default/seed-1"].error
    assert sum(s.status == "finished" for s in by.values()) == 3
    monkeypatch.setattr(runner, "run_cell", real)
    assert all(s.status == "finished" for s in run_experiment(spec(), tmp_path / "E"))  # resume retries it


def test_cells_train_with_the_configuration_the_experiment_started_with(tmp_path, monkeypatch, shipped_prior_dir):
    """A prior that gains fine-tuning settings (forge calibrate --write) between an experiment's start and
    its resume changes what the spec resolves to; every cell, started or not, keeps the settings the
    experiment started with (EXP/configs.json), so its cells stay comparable."""
    import shutil

    import forge.evolution.loop as loop
    from forge.adapt.body_settings import BodySettings, write_body_settings
    from forge.errors import Interrupted

    prior = tmp_path / "prior"
    shutil.copytree(shipped_prior_dir, prior)
    grid = spec(methods=("forge-island",), seeds=(0, 1), prior=str(prior),
                settings=("designer=synthetic", "generations=2", "population=3", "islands=2", "capacity=3", "budget=50"))
    first, second = grid.cells()
    root = tmp_path / "E"

    def stopped(self, state):  # the run is stopped before its first generation trains anything
        raise KeyboardInterrupt

    monkeypatch.setattr(loop.Evolution, "_generation", stopped)
    with pytest.raises(Interrupted):
        run_experiment(grid, root)
    assert set(json.loads((root / "configs.json").read_text())) == {first.path, second.path}
    write_body_settings(prior, BodySettings("cpu", {"actor_anchor": 4.0}, {"task": "cheetah-run"}))
    assert grid.run_config(first).adapt_from_prior == ("actor_anchor",)
    with pytest.raises(ConfigError, match="holds a run with a different configuration"):
        loop.run_evolution(grid.run_config(first), root / first.path)  # the rebuilt config would be refused

    trained = {}
    monkeypatch.setattr(loop, "run_evolution", lambda config, run_dir, **kw: trained.update({Path(run_dir).name: config}))
    with pytest.raises(ExperimentIncomplete):  # nothing finishes under the stand-in loop
        run_experiment(grid, root)
    assert {k: c.adapt_config().actor_anchor for k, c in trained.items()} == {"seed-0": 0.0, "seed-1": 0.0}
    # an experiment from before configs.json: a started cell goes on as its run directory says, a new one
    # takes what its spec resolves to now
    (root / "configs.json").unlink()
    with pytest.raises(ExperimentIncomplete):
        run_experiment(grid, root)
    assert {k: c.adapt_config().actor_anchor for k, c in trained.items()} == {"seed-0": 0.0, "seed-1": 4.0}
