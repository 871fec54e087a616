"""Fixtures several test files share: the cheetah task, the shipped and a tiny untrained prior, a
loopback LLM server and a finished synthetic run. Builders and test doubles live in tests/helpers.py."""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
from pathlib import Path

import pytest

import forge


def pytest_configure(config):
    """A suite started in the background (nohup, ``&``, cron) inherits SIGINT ignored, and Python then
    never raises KeyboardInterrupt; the tests of Ctrl-C need SIGINT as a terminal has it."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    _own_ray_directory()


_RAY_TMPDIR: str | None = None


def _own_ray_directory() -> None:
    """Under pytest-xdist every worker runs Ray on its own terms. Ray writes the address of the last
    cluster it started as a head (``ray.cluster_utils.Cluster``, ``ray start``) into its temp directory,
    and a plain ``ray.init()`` joins that cluster: so each worker keeps its sessions in a directory of its
    own, or its local Ray instance could attach to the two-node cluster another worker's test has up.
    And Ray starts its workers niced (15), so a Ray test's tasks would wait behind whatever test the
    other worker runs: here they compete as equals, as the suite run in one process has them."""
    global _RAY_TMPDIR
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker:
        return
    os.environ.setdefault("RAY_worker_niceness", "0")
    if "RAY_TMPDIR" not in os.environ:
        _RAY_TMPDIR = tempfile.mkdtemp(prefix=f"ray-{worker}-", dir="/tmp")  # short: Ray's socket paths are bounded
        os.environ["RAY_TMPDIR"] = _RAY_TMPDIR


def pytest_unconfigure(config):
    if _RAY_TMPDIR is not None:
        shutil.rmtree(_RAY_TMPDIR, ignore_errors=True)


SHIPPED_PRIOR = Path(forge.__file__).parent / "data" / "priors" / "cheetah-quickstart-v2"


@pytest.fixture(scope="session")
def cheetah():
    """The cheetah-run task spec."""
    from forge.tasks import get_task

    return get_task("cheetah-run")


@pytest.fixture(scope="session")
def shipped_prior_dir() -> Path:
    """The quickstart's cheetah prior shipped inside the package (read-only: copy it to damage it)."""
    return SHIPPED_PRIOR


@pytest.fixture(scope="session")
def shipped_prior(shipped_prior_dir):
    from forge.prior import SkillPrior

    return SkillPrior.load(shipped_prior_dir)


@pytest.fixture(scope="module")
def tiny_prior(cheetah):
    """An untrained cheetah prior with small networks and 2,000 buffer rows: fast to fine-tune from."""
    from forge.adapt.bench import untrained_prior

    return untrained_prior(cheetah, hidden=64, feature_dim=8, rows=2000)


@pytest.fixture
def chat_server():
    """A loopback OpenAI-compatible chat server (forge.designers.loopback) that answers with valid rewards."""
    from forge.designers.loopback import LoopbackChatServer

    server = LoopbackChatServer()
    yield server
    server.close()


@pytest.fixture
def finished_run(tmp_path):
    """A finished three-generation synthetic run (its outcome; the directory is ``outcome.run_dir``)."""
    from helpers import make_run

    return make_run(tmp_path)
