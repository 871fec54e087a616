"""A run that cannot work says so before anything trains: a non-zero exit, no traceback, one sentence
naming the file or setting, and nothing written to the run directory."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from forge.cli import build_app

SYN = ["--set", "trainer=forge.testing.synthetic:train"]


@pytest.fixture(scope="module")
def prior(tmp_path_factory, shipped_prior_dir) -> Path:
    out = tmp_path_factory.mktemp("priors") / "cheetah"
    shutil.copytree(shipped_prior_dir, out)
    return out


def damaged(prior: Path, tmp_path: Path, how: str) -> Path:
    out = tmp_path / f"prior-{how}"
    shutil.copytree(prior, out)
    if how == "manifest":
        (out / "manifest.json").write_text('{"embodiment": "chee')
    elif how == "networks":
        (out / "networks.safetensors").write_bytes(b"not tensors at all")
    elif how == "buffer":
        path = out / "buffer" / "observations.npy"
        path.write_bytes(path.read_bytes()[:1000])  # a copy cut short
    elif how == "buffer-json":
        (out / "buffer" / "buffer.json").write_text("[1, 2")
    return out


def evolve(tmp_path: Path, *args: str):
    run = tmp_path / "run"
    res = CliRunner().invoke(build_app(), ["evolve", "--task", "cheetah-run", "--budget", "10", "--population", "2",
                                           "--generations", "1", *args, "--out", str(run)])
    return res, "".join(res.output.split()), run


def assert_refused(res, text: str, run: Path, *needles: str) -> None:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and res.exception is None or isinstance(res.exception, SystemExit)
    for needle in needles:  # compared without whitespace: the console folds long paths anywhere
        assert "".join(needle.split()) in text, (needle, res.output)
    assert not (run / "state.json").exists() and not (run / "individuals").exists()


@pytest.mark.parametrize("how, needle", [
    ("manifest", "manifest.json is damaged"),
    ("networks", "is damaged"),
    ("buffer", "observations.npy is damaged"),
    ("buffer-json", "buffer.json is damaged"),
])
def test_a_damaged_prior_is_named_before_anything_trains(prior, tmp_path, how, needle):
    bad = damaged(prior, tmp_path, how)
    res, text, run = evolve(tmp_path, "--prior", str(bad), "--designer", "mutate")
    assert_refused(res, text, run, needle, str(bad.name))


def test_an_empty_prior_directory_and_another_body(prior, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    res, text, run = evolve(tmp_path, "--prior", str(empty), "--designer", "mutate")
    assert_refused(res, text, run, "holds no skill prior", "forge pretrain")
    res = CliRunner().invoke(build_app(), ["evolve", "--task", "humanoid-locomotion", "--prior", str(prior),
                                           "--designer", "mutate", "--out", str(tmp_path / "h")])
    assert_refused(res, "".join(res.output.split()), tmp_path / "h", "'cheetah' body", "--embodiment humanoid")


@pytest.mark.parametrize("setting, needle", [
    ("adapt.lr=-1", "adapt.lr must be positive"),
    ("adapt.batch_size=abc", "adapt.batch_size must be a whole number"),
    ("adapt.gamma=1.5", "adapt.gamma must lie strictly between 0 and 1"),
    ("seed=1.5", "evolution.seed must be a whole number, got 1.5"),
    ("budget=abc", "evolution.budget must be a whole number"),
    ("executor.timeout_s=-1", "executor.timeout_s must be positive"),
    ("propose_workers=0", "propose_workers must be at least 1"),
    ("adapt.keep_best_margin=0.01", "task 'cheetah-run' cannot fall"),  # a margin with no probing keeper
])
def test_a_setting_that_cannot_work_names_itself(prior, tmp_path, setting, needle):
    res, text, run = evolve(tmp_path, "--prior", str(prior), "--designer", "mutate", "--set", setting)
    assert_refused(res, text, run, needle)


def test_a_trainer_that_does_not_import(tmp_path):
    res, text, run = evolve(tmp_path, "--designer", "synthetic", "--set", "trainer=nosuch.mod:fn")
    assert_refused(res, text, run, "cannot import trainer 'nosuch.mod:fn'")


def test_reward_files_are_validated_up_front(prior, tmp_path):
    empty = tmp_path / "empty.py"
    empty.write_text("")
    hostile = tmp_path / "hostile.py"
    hostile.write_text("import os\n\ndef compute_reward(observation, action):\n    return 0.0, {}\n")
    for path, needle in ((empty, "is empty"), (hostile, "is not a usable reward for cheetah-run")):
        res, text, run = evolve(tmp_path, *SYN, "--reward-file", str(path))
        assert_refused(res, text, run, str(path.name), needle)


@pytest.mark.parametrize("args, needle", [
    (["--designer", "mutate", "--reward-file", "R"], "read only by the scripted designer"),
    (["--designer", "synthetic", "--executor", "serial", "--ray-address", "127.0.0.1:1"], "with the serial executor"),
])
def test_options_that_contradict_each_other(prior, tmp_path, args, needle):
    reward = tmp_path / "r.py"
    reward.write_text(json.dumps(1))
    args = [str(reward) if a == "R" else a for a in args]
    res, text, run = evolve(tmp_path, "--prior", str(prior), *SYN, *args)
    assert_refused(res, text, run, needle)


def test_out_naming_a_plain_file_is_refused(tmp_path):
    plain = tmp_path / "plain"
    plain.write_text("mine")
    for args in (["evolve", "--task", "cheetah-run", *SYN, "--designer", "synthetic", "--out", str(plain)],
                 ["propose", "--task", "cheetah-run", "--designer", "mutate", "-n", "1", "--out", str(plain)]):
        res = CliRunner().invoke(build_app(), args)
        text = "".join(res.output.split())
        assert res.exit_code == 2 and "isafile" in text and "Traceback" not in res.output, res.output
    assert plain.read_text() == "mine"


def test_an_llm_address_without_its_scheme_is_refused_at_once(tmp_path, monkeypatch):
    monkeypatch.setenv("FORGE_LLM_BASE_URL", "localhost:8000/v1")
    res, text, run = evolve(tmp_path, *SYN, "--designer", "llm")
    assert_refused(res, text, run, "needs its scheme", "http://localhost:8000/v1")


def test_an_unreachable_ray_address_is_refused_at_once(tmp_path):
    import socket
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    t0 = time.monotonic()
    res, text, run = evolve(tmp_path, *SYN, "--designer", "synthetic", "--ray-address", f"127.0.0.1:{port}")
    assert res.exit_code == 2 and "nothinganswersattheRayaddress" in text, res.output
    assert time.monotonic() - t0 < 30  # Ray's own retries took over 90 s


def test_a_task_file_cannot_replace_a_built_in_task(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text("from forge.tasks import gym_task\n"
                 "gym_task('cheetah-run', 'HalfCheetah-v5', lambda signals: 0.0, embodiment='mycheetah')\n")
    res = CliRunner().invoke(build_app(), ["--task-file", str(f), "tasks"])
    text = "".join(res.output.split())
    assert res.exit_code == 2 and "isabuilt-intaskandcannotbereplaced" in text, res.output


@pytest.mark.parametrize("damage", ["state.json", "config.json", "result.json"])
def test_resume_and_report_name_a_damaged_run_file(finished_run, damage):
    run = finished_run.run_dir
    target = run / damage if damage != "result.json" else next((run / "individuals").iterdir()) / "result.json"
    target.write_text(target.read_text()[: len(target.read_text()) // 2])  # cut short, as a crash mid-write would
    for args in (["resume", str(run)], ["report", str(run)]):
        res = CliRunner().invoke(build_app(), args)
        text = "".join(res.output.split())
        if damage == "state.json" and args[0] == "report":
            continue  # the report does not read the state
        assert res.exit_code == 2 and "Traceback" not in res.output, (args, res.output)
        assert "isdamaged" in text and damage in text, (args, res.output)


def test_resume_names_a_damaged_parent_checkpoint(tmp_path):
    """A run stopped in generation 1 whose parent checkpoint was then damaged: resume says which."""
    from forge.evolution import build_run_config
    from forge.evolution.loop import RunInterrupted, run_evolution
    from forge.testing.synthetic import SyntheticDesigner

    from helpers import InProcessExecutor

    class StopInGenerationOne(InProcessExecutor):
        def run(self, jobs, on_result, on_event=None):
            for job in jobs:
                if job.id.startswith("g01"):
                    raise KeyboardInterrupt
                super().run([job], on_result, on_event)

    cfg = build_run_config(task="cheetah-run", designer="synthetic", generations=2, population=2, islands=1,
                           budget=10, overrides=SYN[1:])
    run = tmp_path / "run"
    with pytest.raises(RunInterrupted):
        run_evolution(cfg, run, designer=SyntheticDesigner(), executor=StopInGenerationOne())
    for ck in (run / "individuals").glob("g00-*/checkpoint/*.safetensors"):
        ck.write_bytes(b"garbage")
    res = CliRunner().invoke(build_app(), ["resume", str(run)])
    text = "".join(res.output.split())
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert "thecheckpointofg00-" in text and "isdamaged" in text


def test_coverage_names_a_damaged_prior(prior, tmp_path):
    for how, needle in (("manifest", "manifest.jsonisdamaged"), ("buffer", "observations.npyisdamaged")):
        bad = damaged(prior, tmp_path, how)
        res = CliRunner().invoke(build_app(), ["coverage", str(bad)])
        text = "".join(res.output.split())
        assert res.exit_code == 2 and needle in text and "Traceback" not in res.output, res.output


def test_a_user_task_registered_twice_says_so(caplog):
    import logging

    from forge.tasks import gym_task, unregister

    try:
        with caplog.at_level(logging.WARNING, logger="forge.tasks.registry"):
            gym_task("twice-registered", "Pendulum-v1", lambda s: 0.0)
            gym_task("twice-registered", "Pendulum-v1", lambda s: 1.0)
        assert any("registered again" in r.getMessage() for r in caplog.records)
    finally:
        unregister("twice-registered")
