"""forge.software: the versions and source commit a result records, and what a resume says when they changed."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
from pathlib import Path

import pytest

from forge.software import (describe_source, rows_made_otherwise, software, software_changes, software_text,
                            source_commit, versions)


needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.email=t@example.org", "-c", "user.name=t",
                           "-c", "commit.gpgsign=false", *args], capture_output=True, text=True, check=True).stdout.strip()


def test_versions_name_forge_its_libraries_and_python():
    found = versions()
    assert list(found) == ["forge", "torch", "gymnasium", "mujoco", "ray", "stable-baselines3", "sb3-contrib",
                           "colorednoise", "python"]
    assert found["torch"].startswith("2.") and found["python"].count(".") == 2


@needs_git
def test_the_source_commit_of_a_checkout_and_a_digest_of_its_uncommitted_edits(tmp_path):
    repo = tmp_path / "repo"
    (repo / "pkg").mkdir(parents=True)
    git(repo, "init", "-q")
    (repo / ".gitignore").write_text("*.pyc\n")
    (repo / "pkg" / "a.py").write_text("x = 1\n")
    (repo / "README").write_text("outside the package\n")
    git(repo, "add", ".")
    git(repo, "commit", "-q", "-m", "one")
    head = git(repo, "rev-parse", "HEAD")
    clean = {"commit": head, "dirty": False}
    assert source_commit(repo / "pkg") == clean
    (repo / "pkg" / "cache.pyc").write_bytes(b"ignored")  # ignored files and edits outside the package
    (repo / "README").write_text("edited\n")
    assert source_commit(repo / "pkg") == clean
    (repo / "pkg" / "a.py").write_text("x = 2\n")
    edited = source_commit(repo / "pkg")
    assert edited["commit"] == head and edited["dirty"] and len(edited["edits_sha256"]) == 64
    assert source_commit(repo / "pkg") == edited  # the same edits, the same record
    # the digest reads the files, so git's diff settings do not change it
    git(repo, "config", "diff.noprefix", "true")
    git(repo, "config", "color.ui", "always")
    assert source_commit(repo / "pkg") == edited
    (repo / "pkg" / "a.py").write_text("x = 3\n")
    assert source_commit(repo / "pkg")["edits_sha256"] != edited["edits_sha256"]
    (repo / "pkg" / "a.py").write_text("x = 1\n")
    (repo / "pkg" / "new.py").write_text("y = 2\n")  # a new module is code that runs
    assert source_commit(repo / "pkg")["dirty"] is True
    (repo / "pkg" / "new.py").unlink()
    (repo / "pkg" / "a.py").unlink()
    assert source_commit(repo / "pkg")["dirty"] is True  # a deleted module too
    git(repo, "checkout", "-q", "--", "pkg")
    assert source_commit(repo / "pkg") == clean
    site = repo / "venv" / "site-packages" / "forge"  # an installed copy inside someone's checkout
    site.mkdir(parents=True)
    (site / "__init__.py").write_text("")
    assert source_commit(site) is None  # git tracks nothing there: no commit of ours to report
    elsewhere = tmp_path / "elsewhere"  # not in any checkout: an installed wheel's case
    elsewhere.mkdir()
    assert source_commit(elsewhere) is None


def test_software_adds_the_source_only_where_forge_runs_from_a_checkout(monkeypatch):
    import forge.software as sw

    monkeypatch.setattr(sw, "source_commit", lambda path=None: None)
    assert "source" not in software() and software() == versions()
    monkeypatch.setattr(sw, "source_commit", lambda path=None: {"commit": "a" * 40, "dirty": False})
    assert software()["source"] == {"commit": "a" * 40, "dirty": False}


def test_what_changed_between_two_records():
    before = {"forge": "0.1.0", "torch": "2.13.0", "source": {"commit": "a" * 40, "dirty": False}}
    assert software_changes(before, dict(before)) == []
    assert software_changes(None, before) == [] and software_changes({}, before) == []  # nothing was recorded
    now = {"forge": "0.2.0", "torch": "2.13.0", "source": {"commit": "b" * 40, "dirty": False}}
    assert software_changes(before, now) == ["forge: 0.1.0 -> 0.2.0", "source: aaaaaaaaaa -> bbbbbbbbbb"]
    # the same commit with other uncommitted changes is other code; with the same changes it is not
    dirty = dict(before, source={"commit": "a" * 40, "dirty": True, "edits_sha256": "1234abcd" * 8})
    assert software_changes(dirty, dirty) == []
    edited_again = dict(before, source={"commit": "a" * 40, "dirty": True, "edits_sha256": "99" * 32})
    assert software_changes(dirty, edited_again) == ["source: aaaaaaaaaa with uncommitted changes 1234abcd -> "
                                                     "aaaaaaaaaa with uncommitted changes 99999999"]
    # a side without a checkout (a wheel, a Ray worker's shipped copy) says nothing about the source
    assert software_changes(before, {"forge": "0.1.0", "torch": "2.13.0"}) == []
    assert describe_source({"commit": "a" * 40, "dirty": None}) == "aaaaaaaaaa (uncommitted changes unknown)"
    assert software_changes({"forge": "0.1.0", "ray": "2.6"}, {"forge": "0.1.0"}) == ["ray: 2.6 -> not installed"]
    assert describe_source(None) == "no git checkout"
    # a record written before a library was recorded (sb3-contrib, colorednoise) is not a change
    assert software_changes(before, dict(before, **{"sb3-contrib": "2.7.0", "colorednoise": "2.2.0"})) == []


def test_a_study_counts_the_rows_made_otherwise():
    now = {"forge": "0.2.0"}
    rows = [{"software": {"forge": "0.1.0"}}, {"software": {"forge": "0.2.0"}}, {}, {"software": {"forge": "0.0.9"}}]
    assert rows_made_otherwise(rows, now) == (2, ["forge: 0.1.0 -> 0.2.0"])
    assert rows_made_otherwise(rows[1:3], now) == (0, [])


def test_a_run_records_its_software_and_a_resume_under_other_software_says_so(tmp_path, caplog, monkeypatch):
    from forge.evolution.resume import resume_run
    from forge.testing.synthetic import SyntheticDesigner

    from helpers import InProcessExecutor, make_run

    import forge.software as sw

    monkeypatch.setattr(sw, "source_commit", lambda path=None: {"commit": "d" * 40, "dirty": False})
    outcome = make_run(tmp_path)
    config_path = outcome.run_dir / "config.json"
    stored = json.loads(config_path.read_text())
    assert stored["resolved"]["software"] == json.loads(json.dumps(software()))
    with caplog.at_level(logging.WARNING, logger="forge.evolution.loop"):
        resume_run(outcome.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor())
    assert "other software" not in caplog.text
    stored["resolved"]["software"]["forge"] = "0.0.1"
    config_path.write_text(json.dumps(stored))
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="forge.evolution.loop"):
        resume_run(outcome.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor(), generations=4)
    assert f"last run under other software (forge: 0.0.1 -> {versions()['forge']}" in caplog.text
    assert "trained from generation 3 on" in caplog.text
    resolved = json.loads(config_path.read_text())["resolved"]
    assert resolved["software"]["forge"] == "0.0.1"  # what started it stays recorded
    assert resolved["resumed_under"] == [{"generation": 3, "software": json.loads(json.dumps(software()))}]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="forge.evolution.loop"):  # the same software again: no news
        resume_run(outcome.run_dir, designer=SyntheticDesigner(), executor=InProcessExecutor(), generations=5)
    assert "other software" not in caplog.text
    assert len(json.loads(config_path.read_text())["resolved"]["resumed_under"]) == 1

    from forge.report.html import made_with

    assert made_with(resolved) == (f"{software_text(resolved['software'])}; from generation 3: "
                                   f"{software_text(software())}")
    assert made_with({}) == "not recorded (made before results recorded their software)"


@pytest.mark.parametrize("recorded", [True, False])
def test_coverage_says_what_made_a_prior(recorded):
    from forge.prior.coverage import software_line

    made = {"forge": "0.1.0", "torch": "2.13.0", "mujoco": "3.3.0",
            "source": {"commit": "c" * 40, "dirty": True, "edits_sha256": "0f" * 32}}
    line = software_line(made if recorded else None)
    assert line == ("made with: forge 0.1.0, torch 2.13.0, mujoco 3.3.0 (source cccccccccc with uncommitted changes 0f0f0f0f)"
                    if recorded else "made with: not recorded (made before results recorded their software)")


def test_coverage_names_the_software_that_began_a_resumed_prior():
    from forge.prior.coverage import software_line

    old, mid, new = ({"forge": v, "torch": "2.13.0", "mujoco": "3.3.0"} for v in ("0.1.0", "0.1.1", "0.2.0"))
    assert software_line(new, [old, mid]) == ("made with: forge 0.2.0, torch 2.13.0, mujoco 3.3.0; begun under "
                                              "forge 0.1.0, torch 2.13.0, mujoco 3.3.0, then forge 0.1.1, "
                                              "torch 2.13.0, mujoco 3.3.0")
    assert software_line(new, []) == software_line(new)  # a prior pretrained in one go
