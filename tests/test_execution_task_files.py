"""A job carries its --task-file texts, so a worker on a machine without the driver's files still
knows the task (the file is copied under the temp directory there, keyed by its text)."""

from __future__ import annotations

import pytest

from forge.adapt.config import AdaptConfig
from forge import tasks
from forge.errors import ConfigError
from forge.execution import jobs
from forge.execution.jobs import CandidateJob, run_job, task_file_payload
from forge.testing.synthetic import TRAINER, reward_source

TASK_FILE = (
    "import numpy as np\n"
    "from forge.tasks import gym_task\n"
    "gym_task('{name}', 'MountainCarContinuous-v0',\n"
    "         fitness=lambda s: float(np.max(s['position'])),\n"
    "         signals={{'position': lambda env, obs, action, info: obs[0]}},\n"
    "         fitness_description='furthest position reached')\n"
)


def _job(name: str, files) -> CandidateJob:
    return CandidateJob(id="c", task=name, reward_source=reward_source(0.3), budget=20, learner="forge-sf",
                        seed=0, adapt_config=AdaptConfig(), uses_prior=False, task_files=files)


def test_a_worker_without_the_file_loads_the_text_the_job_carries(tmp_path, monkeypatch):
    monkeypatch.setattr(jobs.tempfile, "gettempdir", lambda: str(tmp_path / "worker-tmp"))
    driver_file = tmp_path / "driver" / "remote_task.py"
    driver_file.parent.mkdir()
    driver_file.write_text(TASK_FILE.format(name="remote-mountaincar"))
    payload = task_file_payload([driver_file])
    driver_file.unlink()  # the worker's machine has no such file
    try:
        out = run_job(_job("remote-mountaincar", payload), TRAINER, None)
        assert out["error"] is None, out["error"]
        copies = list((tmp_path / "worker-tmp" / "forge-task-files").glob("*/remote_task.py"))
        assert len(copies) == 1 and copies[0].read_text() == payload[0][1]
        assert run_job(_job("remote-mountaincar", payload), TRAINER, None)["error"] is None  # imported once
        assert len(list((tmp_path / "worker-tmp" / "forge-task-files").glob("*/remote_task.py"))) == 1
    finally:
        tasks.unregister("remote-mountaincar")


def test_the_driver_path_is_used_when_it_holds_the_same_text(tmp_path, monkeypatch):
    monkeypatch.setattr(jobs.tempfile, "gettempdir", lambda: str(tmp_path / "worker-tmp"))
    path = tmp_path / "shared_task.py"
    path.write_text(TASK_FILE.format(name="shared-mountaincar"))
    try:
        assert run_job(_job("shared-mountaincar", task_file_payload([path])), TRAINER, None)["error"] is None
        assert not (tmp_path / "worker-tmp").exists()  # a shared file system needs no copy
    finally:
        tasks.unregister("shared-mountaincar")


def test_an_unreadable_task_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        task_file_payload([tmp_path / "missing.py"])
