"""Choosing a body's fine-tuning settings (forge.studies.calibration) and the prior carrying them
(forge.adapt.body_settings): the choice rule on hand-made numbers, a calibration's cells equal to what
a run's child gets, a killed calibration resuming cell by cell, and runs picking the settings up."""

from __future__ import annotations

import json

import pytest
import torch
from typer.testing import CliRunner

from forge.adapt import AdaptConfig, train_candidate
from forge.adapt.bench import untrained_prior
from forge.adapt.body_settings import BodySettings, read_body_settings, settings_path, write_body_settings
from forge.studies.calibration import (
    CELLS_FILE, DEFAULT_CANDIDATES, Candidate, CalibrationSpec, CandidateSummary, choose, explain, level_with,
    parse_candidate, reward_digest, run_calibration, separation, table_rows,
)
from forge.cli import build_app
from forge.errors import ConfigError
from forge.evolution import build_run_config
from forge.tasks import get_task

REWARD = "def compute_reward(observation):\n    return float(observation[8]), {'v': float(observation[8])}\n"
FAST = (("batch_size", 32), ("relabel_size", 500))


@pytest.fixture(scope="module")
def prior_dir(tmp_path_factory):
    """A small untrained cheetah prior saved the way forge pretrain leaves one."""
    prior = untrained_prior(get_task("cheetah-run"), hidden=32, feature_dim=8, rows=1000)
    return prior.save(tmp_path_factory.mktemp("prior") / "cheetah")


def _spec(**changes) -> CalibrationSpec:
    settings = dict(task="cheetah-run", reward_sha256=reward_digest(REWARD),
                    candidates=(Candidate("preset", FAST), Candidate("slow", FAST + (("lr", 1e-5),))),
                    seeds=(0, 1), budget=100, eval_episodes=1)
    settings.update(changes)
    return CalibrationSpec(**settings)


def test_candidates_parse_by_name_or_by_settings():
    assert parse_candidate("keep-start") == DEFAULT_CANDIDATES[2]
    assert parse_candidate("probe-same").overrides() == {**parse_candidate("probe-best").overrides(),
                                                         "keep_best_probe_same_starts": True}
    for candidate in DEFAULT_CANDIDATES:  # every default is a valid setting of the cpu preset
        AdaptConfig.from_preset("cpu", **candidate.overrides())
    assert parse_candidate("mine:lr=1e-4,actor_delay=2") == Candidate("mine", (("lr", 1e-4), ("actor_delay", 2)))
    with pytest.raises(ConfigError, match="unknown candidate 'fast'"):
        parse_candidate("fast")
    with pytest.raises(ConfigError, match="candidate 'bad'.*adapt.lr must be positive"):
        _spec(candidates=(Candidate("bad", (("lr", -1.0),)),))
    with pytest.raises(ConfigError, match="candidate names must differ"):
        _spec(candidates=(Candidate("a"), Candidate("a", (("lr", 1e-4),))))
    with pytest.raises(ConfigError, match="leave initial_policy out"):
        _spec(candidates=(Candidate("f", (("initial_policy", "fresh"),)),))
    assert _spec().env_steps == 2 * 2 * 100


def test_the_mean_rule_takes_the_best_mean_a_tie_goes_to_the_earlier_and_a_failure_cannot_win():
    a, b, c = Candidate("preset"), Candidate("b", (("lr", 1e-4),)), Candidate("c", (("lr", 1e-5),))
    summaries = [CandidateSummary(a, (1.0, 2.0, 3.0)), CandidateSummary(b, (0.5, 2.5, 3.0)),
                 CandidateSummary(c, (9.0, 9.0), failed=1)]
    assert choose(summaries, "mean").candidate == a  # 2.0 each: the earlier one
    summaries[1] = CandidateSummary(b, (0.5, 2.5, 3.1))
    assert choose(summaries, "mean").candidate == b and choose(summaries, "mean").worst == 0.5
    for rule in ("mean", "steady", "worst"):
        with pytest.raises(ConfigError, match="no candidate finished"):
            choose([CandidateSummary(c, (), failed=2)], rule)
    with pytest.raises(ConfigError, match="unknown calibration rule 'best'; choose one of steady, mean, worst"):
        choose(summaries, "best")
    # b leads a by 0.033 with stds of 1.36 and 1.0 over 3 seeds: a standard error of 0.98, no clear lead
    apart = separation(summaries, summaries[1])
    assert apart.runner_up == "preset" and apart.lead == pytest.approx(0.1 / 3)
    assert apart.standard_error == pytest.approx(((1.0 + 1.361371857 ** 2) / 3) ** 0.5, rel=1e-6) and not apart.clear
    far = [CandidateSummary(a, (1.0, 1.1, 0.9)), CandidateSummary(b, (3.0, 3.1, 2.9))]
    assert separation(far, far[1]).clear and separation(far[:1], far[0]) is None
    # the chosen one compares by name: a summary made again is the same candidate, never its own runner-up
    again = separation(far, CandidateSummary(b, (3.0, 3.1, 2.9)))
    assert again.runner_up == "preset" and again.lead == pytest.approx(2.0)
    assert separation(far, far[0]).lead == pytest.approx(-2.0)  # behind the best mean: a negative lead


def test_the_steady_rule_takes_a_clear_leader_and_otherwise_the_best_worst_seed_level_with_it():
    """Ant's third exploration seed, measured (benchmarks/RESULTS.md): the best mean of three seeds rests on
    one seed of 7.24 m; the steady rule takes the setting whose seeds all walk, which held out walked on
    every seed where the lucky one fell to 0.24 m."""
    preset, slower, keep = (Candidate("preset"), Candidate("slower-actor", (("lr", 3e-4),)),
                            Candidate("keep-start", (("actor_anchor", 4.0),)))
    a2 = [CandidateSummary(preset, (2.17, 4.36, 0.75)), CandidateSummary(slower, (7.24, 0.34, 0.24)),
          CandidateSummary(keep, (2.54, 2.13, 2.85))]
    assert choose(a2, "mean").candidate == slower  # 2.61 against 2.51 and 2.43
    assert [s.candidate for s in level_with(a2, a2[1])] == [preset, slower, keep]  # nobody is clearly behind
    assert choose(a2).candidate == keep and choose(a2, "worst").candidate == keep  # worst seeds 0.75, 0.24, 2.13
    assert explain(a2, a2[2], "steady") == (
        "slower-actor has the best mean, but its lead over keep-start (0.1) is within two standard errors of the "
        "seeds' noise (4.65), and of the candidates level with it keep-start's worst seed (2.13) is the best")
    assert explain(a2, a2[2], "worst") == "chosen by its worst seed (2.13); slower-actor has the best mean, 0.1 ahead"
    # a clear lead is kept even when a steadier candidate exists (Ant's seed-0 prior: keep-start by 1.73 m
    # against two standard errors of 1.55, over the preset whose worst seed is lower anyway)
    a0 = [CandidateSummary(preset, (2.33, 1.25, 2.33)), CandidateSummary(slower, (2.33, 0.23, -1.18)),
          CandidateSummary(keep, (2.33, 4.30, 4.47))]
    assert choose(a0).candidate == keep and explain(a0, a0[2], "steady") is None
    clear = [CandidateSummary(preset, (1.0, 1.0, 1.0)), CandidateSummary(slower, (1.9, 2.0, 2.1)),
             CandidateSummary(keep, (0.8, 3.0, 3.1))]
    assert choose(clear).candidate == slower  # keep-start (2.3, worst 0.8) is level; slower-actor's worst is best
    assert choose(clear, "mean").candidate == keep and choose(clear, "worst").candidate == slower
    clear[1:] = [CandidateSummary(slower, (0.9, 1.0, 1.1)), CandidateSummary(keep, (2.8, 3.0, 3.1))]
    assert [s.candidate for s in level_with(clear, clear[2])] == [keep]  # 2.97 clearly ahead of 1.0 and 1.0
    assert choose(clear).candidate == keep
    assert choose(clear[:2], "worst").candidate == preset  # worst seeds 1.0 and 0.9
    assert choose([clear[0], CandidateSummary(slower, (1.0, 1.0, 1.0))], "worst").candidate == preset  # a tie: first
    # a candidate whose mean is level with the leader's but whose seeds failed is never chosen
    failed = [CandidateSummary(preset, (2.0, 2.1)), CandidateSummary(keep, (2.0, 2.1, 2.05), failed=1)]
    assert choose(failed).candidate == preset and choose(failed, "worst").candidate == preset
    # one seed each: no spread to weigh, the best mean (the best worst seed too) is chosen
    single = [CandidateSummary(preset, (1.0,)), CandidateSummary(keep, (1.5,))]
    assert choose(single).candidate == keep and explain(single, single[1], "steady") is None


def test_the_printed_table_shows_a_humanoids_seeds_to_three_decimals_and_a_cheetahs_to_two():
    start = CandidateSummary(Candidate("zero-shot"), (0.033, 0.033, 0.033))
    own = Candidate("own-steps", (("offline_fraction", 0.0),))
    humanoid = [CandidateSummary(Candidate("preset"), (0.030, 0.033, 0.015)),
                CandidateSummary(own, (0.041, 0.028, 0.030), failed=1)]
    assert table_rows(humanoid, start, chosen="own-steps") == [
        ("(zero-shot)", "π(·, z*) before fine-tuning", "0.033 / 0.033 / 0.033", "0.033 ± 0.000", "0.033"),
        ("preset", "the preset as it is", "0.030 / 0.033 / 0.015", "0.026 ± 0.010", "0.015"),
        ("own-steps ✓", "offline_fraction=0.0", "0.041 / 0.028 / 0.030 (1 failed)", "0.033 ± 0.007", "0.028"),
    ]
    cheetah = [CandidateSummary(Candidate("preset"), (2.379, 2.446, 2.815))]
    assert table_rows(cheetah, None, chosen="preset") == [
        ("preset ✓", "the preset as it is", "2.38 / 2.45 / 2.81", "2.547 ± 0.235", "2.379")]

def test_a_calibration_scores_what_a_run_would_and_resumes_cell_by_cell(prior_dir, tmp_path):
    torch.set_num_threads(1)
    spec, out = _spec(), tmp_path / "calibration"
    trained = []
    result = run_calibration(prior_dir, spec, REWARD, out, on_cell=trained.append)  # the serial executor
    assert [(r["candidate"], r["seed"]) for r in trained] == [("zero-shot", 0), ("zero-shot", 1), ("preset", 0),
                                                              ("preset", 1), ("slow", 0), ("slow", 1)]
    # the start's own row: pi(., z*) of the preset's skill fit, evaluated before a single env step of training
    from forge.adapt.finetune import SFFineTuner
    from forge.adapt.reward_env import CandidateReward
    from forge.prior import SkillPrior
    from forge.rewards import RewardProgram
    from forge.tasks import evaluate

    task = get_task("cheetah-run")
    tuner = SFFineTuner(SkillPrior.load(prior_dir), task, CandidateReward(task, RewardProgram.from_source(REWARD, task)),
                        AdaptConfig.from_preset("cpu"), seed=1)
    assert trained[1]["fitness"] == evaluate(task, tuner.policy(), 1, seed=10_000).fitness
    assert result.zero_shot.fitness == (trained[0]["fitness"], trained[1]["fitness"]) and trained[0]["env_steps"] == 0
    assert result.complete and all(r["error"] is None for r in result.rows)
    # a cell is exactly an evolution child's training and evaluation with those settings
    config = AdaptConfig.from_preset("cpu", **dict(FAST), lr=1e-5, eval_episodes=1)
    direct = train_candidate(get_task("cheetah-run"), REWARD, None, 100, config, prior=SkillPrior.load(prior_dir), seed=1)
    assert result.rows[5]["fitness"] == direct.fitness
    # killed during its last cell: the torn line is dropped and only that cell trains again, to the same number
    lines = (out / CELLS_FILE).read_text().splitlines()
    (out / CELLS_FILE).write_text("\n".join(lines[:5]) + "\n" + lines[5][: len(lines[5]) // 2])
    again = []
    resumed = run_calibration(prior_dir, spec, REWARD, out, on_cell=again.append)
    assert [(r["candidate"], r["seed"]) for r in again] == [("slow", 1)]
    assert [s.fitness for s in resumed.summaries] == [s.fitness for s in result.summaries]
    assert resumed.zero_shot == result.zero_shot
    assert resumed.chosen().candidate.name == choose(result.summaries).candidate.name
    record = resumed.record("forge calibrate ...")
    assert record["env_steps"] == 400 and record["chosen"] == resumed.chosen().candidate.name
    assert record["rule"] == "steady" and resumed.record(rule="mean")["rule"] == "mean"
    # the same folder with other settings is refused, not mixed
    with pytest.raises(ConfigError, match="holds a calibration of other settings.*budget"):
        run_calibration(prior_dir, _spec(budget=300), REWARD, out)
    with pytest.raises(ConfigError, match="reward source does not match"):
        run_calibration(prior_dir, spec, REWARD + "\n", out)
    broken = "def compute_reward(observation):\n    return undefined_name, {}\n"
    with pytest.raises(ConfigError, match="reward is rejected for cheetah-run"):
        run_calibration(prior_dir, _spec(reward_sha256=reward_digest(broken)), broken, tmp_path / "broken")
    assert not (tmp_path / "broken").exists()  # nothing was started
    from forge.errors import ForgeError

    with pytest.raises(ForgeError, match="needs a 'humanoid' prior"):
        run_calibration(prior_dir, _spec(task="humanoid-locomotion"), REWARD, tmp_path / "other-body")


def test_a_prior_carries_settings_that_runs_start_from_and_users_override(prior_dir, tmp_path):
    body = BodySettings("cpu", {"actor_anchor": 4.0, "refit_every": 1_000_000}, {"task": "cheetah-run"})
    prior = tmp_path / "prior"
    import shutil

    shutil.copytree(prior_dir, prior)
    assert build_run_config(task="cheetah-run", prior=prior).adapt_from_prior == ()
    write_body_settings(prior, body)
    assert read_body_settings(prior) == body
    cfg = build_run_config(task="cheetah-run", prior=prior, overrides=["adapt.refit_every=500"])
    assert cfg.adapt_config().actor_anchor == 4.0 and cfg.adapt_config().refit_every == 500
    assert cfg.adapt_from_prior == ("actor_anchor",)
    # stored and read back (what a resume does) the run keeps its values and says where they came from
    from forge.evolution.config import RunConfig

    stored = RunConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert stored.adapt_config() == cfg.adapt_config() and stored.adapt_from_prior == ("actor_anchor",)
    # settings chosen for another preset, or a run that trains SAC, leave them alone
    assert build_run_config(task="cheetah-run", prior=prior, method="revolve-auto").adapt_from_prior == ()
    assert build_run_config(task="cheetah-run", prior=prior, overrides=["adapt_preset=paper"]).adapt_from_prior == ()
    # a hand edit gone wrong stops the run with the file's name
    settings_path(prior).write_text('{"preset": "cpu", "settings": {"actor_anchr": 4}}')
    with pytest.raises(ConfigError, match=r"finetune_settings.json: unknown adapt setting\(s\) \['actor_anchr'\]"):
        build_run_config(task="cheetah-run", prior=prior)
    settings_path(prior).write_text("{not json")
    with pytest.raises(ConfigError, match="not readable JSON"):
        read_body_settings(prior)
    with pytest.raises(ConfigError, match="holds no finished skill prior"):
        write_body_settings(tmp_path / "nothing", body)


def test_forge_calibrate_writes_the_choice_that_coverage_then_shows(prior_dir, tmp_path):
    import shutil

    prior, reward = tmp_path / "prior", tmp_path / "reward.py"
    shutil.copytree(prior_dir, prior)
    reward.write_text(REWARD)
    args = ["calibrate", str(prior), "--task", "cheetah-run", "--reward-file", str(reward), "--out", str(tmp_path / "cal"),
            "--candidate", "quick:batch_size=32,relabel_size=500", "--seed", "0", "--budget", "120",
            "--eval-episodes", "1", "--write", "--json"]
    run = CliRunner().invoke(build_app(), args)
    assert run.exit_code == 0, run.output
    payload = json.loads(run.stdout)
    assert [c["name"] for c in payload["candidates"]] == ["preset", "quick"]  # the preset is always tried
    assert len(payload["zero_shot"]["fitness"]) == 1
    assert payload["env_steps"] == 240 and payload["written"] == str(settings_path(prior))
    chosen = read_body_settings(prior)
    assert chosen.calibration["chosen"] == payload["chosen"] and chosen.calibration["task"] == "cheetah-run"
    assert chosen.settings == ({} if payload["chosen"] == "preset" else {"batch_size": 32, "relabel_size": 500})
    assert chosen.calibration["rule"] == "steady" == payload["rule"]
    # a finished study chooses again under another rule without training a cell
    cells = (tmp_path / "cal" / CELLS_FILE).read_text()
    again = CliRunner().invoke(build_app(), args[:-2] + ["--rule", "mean", "--json"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["rule"] == "mean" and (tmp_path / "cal" / CELLS_FILE).read_text() == cells
    wrong = CliRunner().invoke(build_app(), args + ["--rule", "best"])
    assert wrong.exit_code == 2 and "unknown calibration rule 'best'; choose one of steady, mean, worst" in wrong.output
    cover = CliRunner().invoke(build_app(), ["coverage", str(prior)])
    assert cover.exit_code == 0, cover.output
    assert "chosen by forge calibrate on cheetah-run from 2 candidates by the steady rule" in " ".join(cover.stdout.split())
    missing = CliRunner().invoke(build_app(), ["calibrate", str(tmp_path), "--task", "cheetah-run", "--reward-file",
                                               str(reward), "--out", str(tmp_path / "x")])
    assert missing.exit_code == 2 and "holds no finished skill prior" in " ".join(missing.output.split())


def test_forge_evolve_says_which_settings_came_from_the_prior(prior_dir, tmp_path):
    import shutil

    prior = tmp_path / "prior"
    shutil.copytree(prior_dir, prior)
    write_body_settings(prior, BodySettings("cpu", {"actor_anchor": 4.0}))
    taken = tmp_path / "run"
    taken.mkdir()
    (taken / "state.json").write_text("{}")  # the run directory is taken: evolve stops right after configuring
    run = CliRunner().invoke(build_app(), ["evolve", "--task", "cheetah-run", "--prior", str(prior), "--out", str(taken)])
    said = " ".join(run.output.split())
    assert run.exit_code == 2 and "already holds a run" in said
    assert "fine-tuning settings from the prior's finetune_settings.json: actor_anchor=4.0" in said


@pytest.mark.slow
def test_a_calibration_on_ray_runs_its_cells_in_parallel_to_the_serial_numbers(prior_dir, tmp_path):
    ray = pytest.importorskip("ray")
    from forge.evolution.config import ExecutorConfig

    spec = _spec(seeds=(0,), budget=120)
    serial = run_calibration(prior_dir, spec, REWARD, tmp_path / "serial")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = run_calibration(prior_dir, spec, REWARD, tmp_path / "ray", executor_config=ExecutorConfig(kind="ray"))
    finally:
        ray.shutdown()
    by_cell = lambda rows: {(r["candidate"], r["seed"]): r["fitness"] for r in rows}  # noqa: E731
    assert by_cell(on_ray.rows) == by_cell(serial.rows) and len(on_ray.rows) == 2


def test_a_cell_that_keeps_the_best_networks_records_which_it_returned(prior_dir, tmp_path):
    torch.set_num_threads(1)
    spec = _spec(candidates=(Candidate("preset", FAST), Candidate("best", FAST + (("keep_best_window", 1),))),
                 seeds=(0,), zero_shot=False)
    rows = run_calibration(prior_dir, spec, REWARD, tmp_path / "calibration").rows
    assert "keep_best" not in rows[0]
    # 100 steps end no 1000-step cheetah episode: no window is complete, the final networks are returned
    assert rows[1]["keep_best"] == {"window": 1, "kept_from_env_steps": None, "kept_score": None, "last_score": None,
                                    "set_by": "settings"}
    assert rows[1]["fitness"] == rows[0]["fitness"]  # and they are the preset's, step for step


def test_a_resume_refuses_cells_the_code_would_now_run_with_other_settings(prior_dir, tmp_path):
    """A cell records the settings it ran with, resolved for the task; if the preset (or its rule for
    bodies that fall) has changed since, the same candidate would now run otherwise, and a resume stops
    instead of ranking cells made under both as one candidate."""
    torch.set_num_threads(1)
    spec, out = _spec(candidates=(Candidate("preset", FAST),), seeds=(0,), zero_shot=False), tmp_path / "calibration"
    (row,) = run_calibration(prior_dir, spec, REWARD, out).rows
    assert row["settings"] == AdaptConfig.from_preset("cpu", **dict(FAST), initial_policy="prior",
                                                      eval_episodes=1).for_task(get_task("cheetah-run")).recorded()
    made_before = dict(row, settings=dict(row["settings"], lr=0.01, keep_best_window=3))  # as an older preset had it
    (out / CELLS_FILE).write_text(json.dumps(made_before) + "\n")
    with pytest.raises(ConfigError, match=r"(?s)1 finished cell.*preset seed 0: keep_best_window 3 -> 0, lr 0.01 -> 0.001"
                                          r".*another --out"):
        run_calibration(prior_dir, spec, REWARD, out)
    unrecorded = {k: v for k, v in row.items() if k != "settings"}  # a cell from before settings were recorded
    (out / CELLS_FILE).write_text(json.dumps(unrecorded) + "\n")
    trained = []
    assert run_calibration(prior_dir, spec, REWARD, out, on_cell=trained.append).rows == [unrecorded] and not trained


def test_a_resume_keeps_cells_made_under_other_software_and_says_so(prior_dir, tmp_path, caplog):
    import logging

    from forge.software import software

    torch.set_num_threads(1)
    spec, out = _spec(candidates=(Candidate("preset", FAST),), seeds=(0,), zero_shot=False), tmp_path / "calibration"
    (row,) = run_calibration(prior_dir, spec, REWARD, out).rows
    assert row["software"] == software()
    older = dict(row, software=dict(row["software"], torch="2.0.0"))
    (out / CELLS_FILE).write_text(json.dumps(older) + "\n")
    trained = []
    with caplog.at_level(logging.WARNING, logger="forge.studies.calibration"):
        assert run_calibration(prior_dir, spec, REWARD, out, on_cell=trained.append).rows == [older] and not trained
    assert f"1 finished cell(s) made under other software (torch: 2.0.0 -> {software()['torch']})" in caplog.text


def test_a_cell_records_the_software_of_the_worker_that_trained_it(prior_dir, tmp_path):
    """On a cluster a worker may run other code than the driver: each cell keeps its worker's record."""
    from forge.execution import DEFAULT_TRAINER
    from forge.execution.jobs import payload_to_result, run_job
    from forge.prior.artifact import open_prior
    from forge.software import software

    worker = dict(software(), forge="9.9.9")

    class OtherWorker:  # trains in this process, as a worker that reports other software would
        def run(self, jobs, on_result, on_event=None):
            prior = open_prior(prior_dir, "cheetah")
            for job in jobs:
                on_result(job, payload_to_result(dict(run_job(job, DEFAULT_TRAINER, prior), worker_software=worker)))

        def close(self):
            pass

    torch.set_num_threads(1)
    spec = _spec(candidates=(Candidate("preset", FAST),), seeds=(0,), zero_shot=False)
    (row,) = run_calibration(prior_dir, spec, REWARD, tmp_path / "calibration", executor=OtherWorker()).rows
    assert row["software"] == worker
    assert json.loads((tmp_path / "calibration" / CELLS_FILE).read_text())["software"]["forge"] == "9.9.9"
