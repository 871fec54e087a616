"""benchmarks/learning_curves.py: resume bookkeeping and the summary table, on hand-made results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from forge.software import software
from helpers import load_benchmark


@pytest.fixture(scope="module")
def lc():
    return load_benchmark("learning_curves")


def row(lc, start, seed, fits, walls, reward="forward_velocity"):
    cell = lc.Cell(reward, start, seed, "" if start == "sac" else "/p/prior-a", (2500, 5000), 2)
    res = lc.CellResult(cell, [lc.Mark(s, f, 1000.0, w) for s, f, w in zip((2500, 5000), fits, walls)])
    return json.loads(res.to_json())


def test_summary_gives_mean_std_and_time_to_threshold(lc):
    rows = [row(lc, "prior", 0, (1.0, 2.0), (20, 40)), row(lc, "prior", 1, (2.0, 3.0), (22, 44)),
            row(lc, "sac", 0, (0.0, 0.5), (30, 60)), row(lc, "sac", 1, (0.0, 1.6), (31, 62))]
    table = lc.summarise(rows, threshold=1.5).splitlines()
    prior = next(line for line in table if line.startswith("| forward_velocity | prior |"))
    sac = next(line for line in table if line.startswith("| forward_velocity | sac |"))
    assert "| 1.50 ± 0.71 | 2.50 ± 0.71 |" in prior
    assert prior.endswith("| 2/2 seeds, median 31 s, 3.75K steps |")  # 40 s at 5K and 22 s at 2.5K
    assert "| 0.00 ± 0.00 | 1.05 ± 0.78 |" in sac and sac.endswith("| 1/2 seeds |")  # no median when most never reach it


def test_summary_shows_small_fitness_to_two_significant_digits(lc):
    """Humanoid speeds over the full horizon are hundredths of a m/s: two decimals would print every
    spread as 0.00 and rank 0.036 and 0.044 the same."""
    rows = [row(lc, "prior", 0, (0.031, 0.036), (20, 40)), row(lc, "prior", 1, (0.020, 0.044), (22, 44))]
    line = next(x for x in lc.summarise(rows, threshold=0.04).splitlines() if x.startswith("| forward_velocity | prior |"))
    assert "| 0.026 ± 0.008 | 0.040 ± 0.006 |" in line and line.endswith("| 1/2 seeds |")
    assert [lc.decimals_for(v) for v in ([2.55, -0.3], [0.041], [0.0004], [], [0.0])] == [2, 3, 4, 2, 2]


def test_results_file_resumes_by_cell_and_ignores_a_cut_line(lc, tmp_path):
    out = tmp_path / "curves.jsonl"
    first = row(lc, "prior", 0, (1.0, 2.0), (20, 40))
    lc.append_line(out, json.dumps(first))
    with open(out, "a") as f:
        f.write('{"key": "half a line')  # a kill in the middle of a write
    rows = lc.read_results(out)
    assert [r["key"] for r in rows] == [first["key"]]
    same = lc.Cell("forward_velocity", "prior", 0, "/p/prior-a", (2500, 5000), 2)
    other = lc.Cell("forward_velocity", "prior", 1, "/p/prior-a", (2500, 5000), 2)
    done = {r["key"] for r in rows}
    assert same.key() in done and other.key() not in done
    assert lc.parse_overrides(["skill_intercept=true", "lr=0.001", "name=x"]) == (
        ("skill_intercept", True), ("lr", 0.001), ("name", "x"))


def test_prior_settings_become_the_cells_overrides_under_set(lc, tmp_path):
    """--prior-settings reads what forge calibrate --write stored; a --set of the same key wins and the
    cell records one value per key."""
    prior = tmp_path / "prior"
    prior.mkdir()
    with pytest.raises(SystemExit, match="does not exist; store a body's settings with forge calibrate"):
        lc.with_prior_settings(str(prior), ())
    (prior / "finetune_settings.json").write_text(json.dumps(
        {"preset": "cpu", "settings": {"refit_every": 1000000, "actor_anchor": 4.0}}))
    assert lc.with_prior_settings(str(prior), ()) == (("refit_every", 1000000), ("actor_anchor", 4.0))
    assert lc.with_prior_settings(str(prior), (("actor_anchor", 1.0), ("lr", 3e-4))) == (
        ("refit_every", 1000000), ("actor_anchor", 1.0), ("lr", 3e-4))
    (prior / "finetune_settings.json").write_text(json.dumps({"preset": "paper", "settings": {"actor_anchor": 4.0}}))
    with pytest.raises(SystemExit, match="over the 'paper' preset"):
        lc.with_prior_settings(str(prior), ())
    (prior / "finetune_settings.json").write_text(json.dumps({"preset": "cpu", "settings": {"no_such_field": 1}}))
    with pytest.raises(SystemExit, match="finetune_settings.json"):
        lc.with_prior_settings(str(prior), ())


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_crossq_is_a_from_scratch_start_in_the_table(lc):
    rows = [row(lc, "crossq", 0, (0.5, 1.0), (30, 60)), row(lc, "crossq", 1, (0.7, 2.0), (31, 62))]
    for r in rows:
        r["cell"]["prior"] = ""
    line = next(x for x in lc.summarise(rows, threshold=1.5).splitlines() if "| crossq |" in x)
    assert line.startswith("| forward_velocity | crossq |  | 0,1 | 0.60 ± 0.14 | 1.50 ± 0.71 | 1/2 seeds |")


@pytest.mark.parametrize("start", ["sac", "crossq"])
def test_a_task_file_task_trains_from_scratch_on_its_own_reward_file(lc, start):
    """The user-task path: a task registered by a file, a reward program file, a from-scratch learner."""
    # CrossQ's library-default critics (2 x 1024) update about ten times a second on one core: a shorter budget
    budget = 300 if start == "sac" else 130
    cell = lc.Cell("walker2d_reward", start, 0, "", (budget,), 1, (), "walker2d-distance",
                   str(EXAMPLES / "walker2d_reward.py"), (str(EXAMPLES / "walker2d.py"),))
    result = json.loads(lc.run_cell(cell))
    assert result["key"] == cell.key() and [m["env_steps"] for m in result["marks"]] == [budget]
    mark = result["marks"][0]
    assert abs(mark["fitness"]) < 5.0 and 1 <= mark["mean_length"] <= 1000  # metres in one short episode
    assert mark["episode_fitness"] == [mark["fitness"]]  # one evaluation episode: the mean is that episode


def test_a_mark_that_returns_an_earlier_copy_scores_the_replaced_networks_too(lc, tiny_prior, tmp_path,
                                                                             monkeypatch):
    """With keep-best, a mark scores the copy a child ending there returns, and beside it the current
    networks it replaced: here the keeper is made to return the starting copy."""
    from forge.adapt.keep_best import KeepBest

    monkeypatch.setattr(KeepBest, "choice", lambda self: self._pending[0] if self._pending else None)
    tiny_prior.save(tmp_path / "prior")
    cell = lc.Cell("forward_velocity", "prior", 0, str(tmp_path / "prior"), (0, 300), 1,
                   (("keep_best_window", 1), ("relabel_size", 500)))
    result = json.loads(lc.run_cell(cell))
    start, end = result["marks"]
    assert start["kept_from"] is None and start["current_fitness"] is None and end["kept_from"] == 0
    assert end["fitness"] == start["fitness"]  # the starting policy, scored on the same episodes
    assert end["current_fitness"] != end["fitness"]  # 300 updated steps later the current networks differ
    assert result["keep_best"]["window"] == 1 and result["keep_best"]["scores"] == []


def test_a_cell_records_the_settings_it_ran_with_as_resolved_for_its_task(lc, tiny_prior, tmp_path):
    from forge.adapt import AdaptConfig
    from forge.tasks import get_task

    tiny_prior.save(tmp_path / "prior")
    cell = lc.Cell("forward_velocity", "prior", 0, str(tmp_path / "prior"), (0, 200), 1, (("relabel_size", 500),))
    result = json.loads(lc.run_cell(cell))
    assert result["settings"] == lc.cell_settings(cell, get_task("cheetah-run"))
    assert result["software"] == json.loads(json.dumps(software()))  # and the software that made it
    assert result["settings"]["relabel_size"] == 500 and result["settings"]["keep_best_window"] == 0
    fit = result["skill_fit"]  # the cheetah names no states of its own, so only the fit over every row
    assert fit["rows"] == 500 and fit["r2"] == result["skill_r2"] and "r2_task_states" not in fit
    walker = lc.Cell("walker2d_reward", "fresh", 0, "/p/prior", (0, 200), 1, (), "walker2d-distance",
                     str(EXAMPLES / "walker2d_reward.py"), (str(EXAMPLES / "walker2d.py"),))
    falls = lc.cell_settings(walker, lc.cell_task(walker))  # the walker can fall: the preset probes there
    assert falls["keep_best_window"] == 1 and falls["keep_best_probe_same_starts"] is True
    assert falls["initial_policy"] == "fresh"
    sac = lc.Cell("walker2d_reward", "sac", 0, "", (200,), 1, (), "walker2d-distance", "", walker.task_files)
    assert lc.cell_settings(sac, lc.cell_task(sac)) == AdaptConfig.from_preset("cpu").recorded()


def test_a_study_resumed_under_other_software_keeps_its_cells_and_says_so(lc, tmp_path, capsys):
    cell = lc.Cell("forward_velocity", "sac", 0, "", (200,), 2)
    row = lc.CellResult(cell, [lc.Mark(200, 0.5, 1000.0, 3.0)], settings=lc.cell_settings(cell, lc.cell_task(cell)),
                        software=dict(software(), forge="0.0.1"))
    out = tmp_path / "cheetah.jsonl"
    lc.append_line(out, row.to_json())
    argv = ["--starts", "sac", "--seeds", "0", "--checkpoints", "200", "--rewards", "forward_velocity", "--out", str(out)]
    lc.main(argv)
    err = capsys.readouterr().err
    assert f"1 finished cell(s) of this study were made under other software (forge: 0.0.1 -> {software()['forge']})" in err
    assert "1 of 1 cells already in" in err and lc.read_results(out) == [json.loads(row.to_json())]
    lc.append_line(out := tmp_path / "same.jsonl", lc.CellResult(cell, row.marks, settings=row.settings,
                                                                  software=software()).to_json())
    lc.main(argv[:-1] + [str(out)])
    assert "other software" not in capsys.readouterr().err


def test_a_study_resumed_under_settings_that_changed_refuses_to_mix_its_cells(lc, tmp_path):
    """A row made before the preset probed on bodies that fall records keep_best_window 0; the same cell
    now runs with 1. Resuming into that file would put both into one table, so the script stops and says
    which cells and settings differ; a row of the same settings, or one that records none, resumes."""
    walker = dict(task="walker2d-distance", reward_file=str(EXAMPLES / "walker2d_reward.py"),
                  task_files=(str(EXAMPLES / "walker2d.py"),))
    cell = lc.Cell("walker2d_reward", "prior", 0, "/p/prior", (0, 2500), 2, **walker)
    now = lc.cell_settings(cell, lc.cell_task(cell))
    before = dict(now, keep_best_window=0, keep_best_probe_every=0)
    old = json.loads(lc.CellResult(cell, [lc.Mark(2500, 1.0, 100.0, 10.0)], settings=before).to_json())
    assert lc.changed_since([old], [cell]) == [
        "prior seed 0: keep_best_probe_every 0 -> 1000, keep_best_window 0 -> 1"]
    same = json.loads(lc.CellResult(cell, [lc.Mark(2500, 1.0, 100.0, 10.0)], settings=now).to_json())
    unrecorded = dict(same, settings=None)
    newer = dict(same, settings={k: v for k, v in now.items() if k != "keep_best_window"})  # a field it predates
    assert lc.changed_since([same, unrecorded, newer], [cell]) == []
    out = tmp_path / "walker.jsonl"
    lc.append_line(out, json.dumps(old))
    argv = ["--task-file", walker["task_files"][0], "--task", walker["task"], "--reward-file", walker["reward_file"],
            "--prior", "/p/prior", "--starts", "prior", "--seeds", "0", "--checkpoints", "2500", "--out", str(out)]
    with pytest.raises(SystemExit, match="(?s)1 finished cell.*other settings.*keep_best_window 0 -> 1.*another --out"):
        lc.main(argv)
    assert lc.read_results(out) == [old]  # nothing was run or written
