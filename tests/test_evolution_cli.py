"""``forge evolve`` / ``forge resume`` through the CLI: the summary table and one-sentence errors."""

from __future__ import annotations

from typer.testing import CliRunner

from forge.cli import build_app

SYN = ["--designer", "synthetic", "--set", "trainer=forge.testing.synthetic:train"]


def test_evolve_prints_generation_tables_and_refuses_to_overwrite(tmp_path):
    app = build_app()
    run = tmp_path / "run"
    args = ["evolve", "--task", "cheetah-run", *SYN, "--generations", "2", "--population", "3", "--islands", "2",
            "--budget", "20", "--out", str(run)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "generation 0" in res.output and "generation 1" in res.output and "accepted" in res.output
    assert (run / "config.yaml").is_file() and (run / "state.json").is_file()
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 2 and "already holds a run" in " ".join(again.output.split())
    res = CliRunner().invoke(app, ["resume", str(run)])  # a finished run resumes to a no-op
    assert res.exit_code == 0, res.output


def test_evolve_user_errors_are_one_sentence(tmp_path):
    app = build_app()
    cases = [
        (["evolve", "--task", "cheetah-run", "--method", "bogus", *SYN], "unknown method"),
        (["evolve", "--task", "cheetah-run", "--designer", "mutate"], "--prior"),
        (["evolve", "--task", "cheetah-run", *SYN, "--set", "nonsense=1"], "unknown setting"),
        (["evolve", "--task", "cheetah-run", *SYN, "--config", str(tmp_path / "no.yaml")], "does not exist"),
        (["evolve", "--task", "cheetah-run", "--prior", str(tmp_path / "none"), "--designer", "synthetic"], "does not exist"),
    ]
    for args, needle in cases:
        res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "x")])
        assert res.exit_code == 2, (args, res.output)
        assert needle in " ".join(res.output.split()), (args, res.output)
        assert "Traceback" not in res.output
