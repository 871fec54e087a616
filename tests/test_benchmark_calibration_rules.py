"""benchmarks/calibration_rules.py: every draw of seeds plays a calibration, the pick read on the rest, by hand."""

from __future__ import annotations

import json

import pytest

from helpers import load_benchmark


@pytest.fixture(scope="module")
def cr():
    return load_benchmark("calibration_rules")


def test_a_lucky_seed_wins_the_mean_rule_half_the_draws_and_never_the_steady_one(cr):
    # draws of 2 of 4 seeds: the three with lucky's 6.0 give it a mean of 3 against 1, but its spread
    # (a standard error of the difference of 3) leaves them level, and steady's worst seed (1) is best;
    # the three without it are a clear lead of steady's 1 over lucky's 0
    settings = {"lucky": [6.0, 0.0, 0.0, 0.0], "steady": [1.0, 1.0, 1.0, 1.0]}
    by_mean = cr.play(settings, "mean", 2, sac=0.5, lead=0.5)
    assert by_mean["draws"] == 6 and by_mean["picks"] == {"lucky": 0.5, "steady": 0.5}
    # lucky picked on a draw holding its 6.0 leaves [0, 0] held out; steady leaves [1, 1]
    assert by_mean["held_out_mean"] == 0.5 and by_mean["held_out_lowest"] == 0.5 and by_mean["meets"] == 0.5
    steady = cr.play(settings, "steady", 2, sac=0.5, lead=0.5)
    assert steady["picks"] == {"lucky": 0.0, "steady": 1.0} and steady["held_out_mean"] == 1.0 and steady["meets"] == 1.0
    assert cr.play(settings, "worst", 2)["meets"] is None  # no SAC reference: no target to read


def test_the_target_needs_the_ratio_the_lead_and_no_seed_below_a_quarter(cr):
    assert cr.meets_target([1.0, 1.0], sac=0.5, lead=0.5)
    assert not cr.meets_target([0.9, 1.0], sac=0.5, lead=0.5)  # 0.95 is not 0.5 ahead
    assert not cr.meets_target([0.1, 3.0], sac=1.0, lead=0.5)  # 0.1 is below a quarter of 1.0
    assert not cr.meets_target([0.3, 0.3], sac=0.25, lead=0.05)  # 0.05 ahead but 1.2x
    assert cr.meets_target([0.24, 0.26], sac=0.2, lead=0.05)  # 1.25x and 0.05 ahead, to the digit


def test_the_measured_rows_run_and_a_file_of_ones_own_is_read(cr, tmp_path, capsys):
    cr.main(["--json"])
    measured = json.loads(capsys.readouterr().out)
    assert set(measured) == set(cr.MEASURED) and set(measured["Ant A2"]) == {"steady", "mean", "worst"}
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps({"body": {"settings": {"a": [1, 2, 3], "b": [2, 2, 2, 2]}}}))
    with pytest.raises(SystemExit, match="the same seeds"):
        cr.main(["--rows", str(mine)])
    mine.write_text(json.dumps({"body": {"settings": {"a": [1, 2, 3], "b": [2, 2, 2]}}}))
    with pytest.raises(SystemExit, match="--picked must be at least 1 and below the 3 seeds"):
        cr.main(["--rows", str(mine)])
    cr.main(["--rows", str(mine), "--picked", "2"])
    # draws (0, 1) and (0, 2) leave b's worst seed best; (1, 2) has a at 2.5 level with b's 2 and both
    # worst seeds at 2, so the higher mean: a, whose held-out seed is then 1
    assert "| body | steady | a 33 %, b 67 % | 1.67 | 1.67 |  |" in capsys.readouterr().out
