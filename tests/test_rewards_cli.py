"""`forge reward check`: exit status, text and JSON output."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from forge.cli import build_app

GOOD = "Here it is:\n```python\ndef compute_reward(obs, action):\n    return obs[8] - 0.1 * (action ** 2).sum(), {'speed': obs[8]}\n```\n"
BAD = "import numpy as np\nimport os\n\ndef compute_reward(obs):\n    return 0.0, {}\n"
HANG = "def compute_reward(obs):\n    while True:\n        pass\n    return 0.0, {}\n"


def _run(*args):
    return CliRunner().invoke(build_app(), ["reward", "check", *args])


def test_accepted_program_json(tmp_path):
    f = tmp_path / "reply.txt"
    f.write_text(GOOD)
    result = _run("--task", "cheetah-run", str(f), "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["ok"] is True and data["error"] is None
    assert data["components"] == ["speed"]
    assert len(data["reward_sample"]) == 5 and all(isinstance(r, float) for r in data["reward_sample"])


def test_accepted_program_text(tmp_path):
    f = tmp_path / "reward.py"
    f.write_text(GOOD.split("```python\n")[1].split("```")[0])
    result = _run("--task", "cheetah-run", str(f), "--samples", "3")
    assert result.exit_code == 0
    assert "accepted" in result.stdout and "speed" in result.stdout


def test_rejected_program_exits_nonzero(tmp_path):
    f = tmp_path / "bad.py"
    f.write_text(BAD)
    result = _run("--task", "cheetah-run", str(f), "--json")
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert data["ok"] is False and data["stage"] == "validate" and data["lineno"] == 2
    assert data["error"] == "line 2: `import os` — only numpy, math and typing may be imported"
    assert data["reward_sample"] == [] and data["components"] == []
    text = _run("--task", "cheetah-run", str(f))
    assert text.exit_code == 1 and "rejected" in text.stdout and "line 2" in text.stdout


def test_trial_timeout_via_cli(tmp_path):
    f = tmp_path / "hang.py"
    f.write_text(HANG)
    result = _run("--task", "cheetah-run", str(f), "--json", "--timeout", "0.5")
    assert result.exit_code == 1
    assert json.loads(result.stdout)["stage"] == "trial"


def test_usage_errors_exit_2(tmp_path):
    missing = _run("--task", "cheetah-run", str(tmp_path / "nope.py"), "--json")
    assert missing.exit_code == 2 and "does not exist" in json.loads(missing.stdout)["error"]
    f = tmp_path / "r.py"
    f.write_text(GOOD)
    unknown = _run("--task", "no-such-task", str(f))
    assert unknown.exit_code == 2
