"""Test doubles and builders several test files share (fixtures built on them are in conftest.py).

The executors here run the synthetic trainer in the test's own process: tests of the loop, the
store, the reports and the studies are about those, not about process isolation, which
tests/test_execution_serial.py and tests/test_execution_ray.py cover.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType

from forge.evolution.config import EvolutionConfig, RunConfig
from forge.evolution.loop import RunOutcome, run_evolution
from forge.evolution.store import RunStore
from forge.testing.synthetic import TRAINER, SyntheticDesigner


class InProcessExecutor:
    """Runs the synthetic trainer in this process, one job after another, as the loop queues them."""

    name = "inproc"

    def run(self, jobs, on_result, on_event=None):
        from forge.execution.jobs import payload_to_result, run_job

        for job in jobs:
            on_result(job, payload_to_result(run_job(job, TRAINER, None)))

    def close(self):
        pass


class StreamingRecorder(InProcessExecutor):
    """An :class:`InProcessExecutor` that notes when each job started (to see training overlap proposing)."""

    def __init__(self) -> None:
        self.starts: dict[str, float] = {}

    def run(self, jobs, on_result, on_event=None):
        def noted():
            for job in jobs:
                self.starts[job.id] = time.monotonic()
                yield job

        super().run(noted(), on_result, on_event)


class FailsAfter:
    """A designer that passes its first ``calls`` mutations and crossovers to ``inner`` and raises
    ``error`` on every later one: an endpoint that goes away, or a Ctrl-C, in mid-generation. With
    ``answered`` the failing call is still put to ``inner`` first (its answer is paid for, and cached,
    but never stored); ``delay`` seconds pass before the error."""

    def __init__(self, inner, calls: int, error: BaseException | type[BaseException], *, answered: bool = False,
                 delay: float = 0.0) -> None:
        self.inner, self.calls, self.error, self.answered, self.delay = inner, calls, error, answered, delay
        self.seen = 0

    def initial(self, *a, **k):
        return self.inner.initial(*a, **k)

    def mutate(self, *a, **k):
        return self._pass(self.inner.mutate, *a, **k)

    def crossover(self, *a, **k):
        return self._pass(self.inner.crossover, *a, **k)

    def _pass(self, fn, *a, **k):
        self.seen += 1
        if self.seen <= self.calls:
            return fn(*a, **k)
        if self.answered:
            fn(*a, **k)
        time.sleep(self.delay)
        raise self.error


def make_run(tmp_path: Path, designer=None) -> RunOutcome:
    """A finished three-generation synthetic run in ``tmp_path/run`` (what reports and studies read)."""
    cfg = RunConfig(task="cheetah-run", designer="synthetic", trainer=TRAINER,
                    evolution=EvolutionConfig(generations=3, population=5, islands=2, budget=10, seed=2))
    return run_evolution(cfg, tmp_path / "run", designer=designer or SyntheticDesigner(), executor=InProcessExecutor())


TINY_PRIOR = {"explore.steps": 600, "explore.seed_steps": 300, "explore.episode_steps": 100, "train_steps": 120,
              "hidden_dim": 32, "phi.hidden_dim": 32, "feature_dim": 8, "explore.hidden_dim": 32, "rnd.hidden": 32,
              "rnd.out": 16, "batch_size": 32, "explore.batch_size": 32, "cov_samples": 200, "cov_refresh": 25,
              "explore.truncate_stuck": 0, "threads": 1, "device": "cpu"}
"""Prior settings (over the ``cpu`` preset) small enough for a cheetah pretraining of a few seconds."""

TINY_EXPERIMENT = ("designer=synthetic", "trainer=forge.testing.synthetic:train", "generations=2", "population=3",
                   "islands=2", "capacity=3", "budget=50")
"""Settings of a forge experiment small enough for a test: the synthetic designer and trainer, two
generations of three candidates on two islands."""


def experiment_snapshot(root: Path) -> dict:
    """Every finished candidate of every cell under ``root``: fitness (to 12 digits) and reward source,
    so two experiments compare as equal when they found the same programs and scores."""
    from forge.experiment import cell_states

    out = {}
    for s in cell_states(root):
        run = RunStore(root / s.cell.path)
        out[s.cell.path] = {i: (round(run.read_result(i)["fitness"], 12), run.reward_source(i)) for i in run.finished_ids()}
    return out


def forward_velocity_tuner(prior, task=None, relabel_size: int = 2000, **settings):
    """An SFFineTuner of ``prior`` on ``task`` (default ``cheetah-run``) under its ``forward_velocity``
    starter, with the ``cpu`` preset plus ``settings``, seed 0: the fine-tuner most adapt tests train."""
    from forge.adapt import AdaptConfig
    from forge.adapt.finetune import SFFineTuner
    from forge.adapt.reward_env import CandidateReward
    from forge.rewards import RewardProgram
    from forge.tasks import get_task

    task = task if task is not None else get_task("cheetah-run")
    program = RewardProgram.from_source((task.starter_dir / "forward_velocity.py").read_text(), task)
    config = AdaptConfig.from_preset("cpu", relabel_size=relabel_size, **settings)
    return SFFineTuner(prior, task, CandidateReward(task, program), config, seed=0)


def load_benchmark(name: str) -> ModuleType:
    """benchmarks/NAME.py imported as module NAME (the scripts are no package; dataclasses look their
    module up by name, so it is registered in sys.modules)."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
