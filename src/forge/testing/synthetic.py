"""A synthetic learner and designer: the loop, the executors and the benchmarks in seconds.

Neither touches a simulator, a prior or an LLM. The learner's fitness is a pure function of the
reward text and the inherited checkpoint, so runs are exactly repeatable and inheritance visibly
matters (a child adds to its parent's "skill"); markers in the reward text make it raise, crash its
process, hang or return NaN, which is how the executor's containment is exercised. Select them with
``--designer synthetic --set trainer=forge.testing.synthetic:train``. Not a model of learning.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from forge.adapt.candidate import CandidateResult
from forge.adapt.checkpoint import Checkpoint
from forge.designers.base import Proposal

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

TRAINER = "forge.testing.synthetic:train"
_W = re.compile(r"W\s*=\s*([-+0-9.eE]+)")


def weight_of(source: str) -> float:
    m = _W.search(source)
    return float(m.group(1)) if m else 0.0


def reward_source(w: float, note: str = "") -> str:
    tail = f"  # {note}" if note else ""
    return (
        "import numpy as np\n\n\n"
        "def compute_reward(observation):\n"
        f"    W = {w:.6f}{tail}\n"
        "    speed = W * float(observation[8])\n"
        "    return speed, {\"speed\": speed}\n"
    )


def _cpu_work(units: int, size: int) -> float:
    """Deterministic CPU-bound work (float32 matmuls), standing in for gradient steps."""
    if units <= 0:
        return 0.0
    import torch

    g = torch.Generator().manual_seed(0)
    a = torch.randn(size, size, generator=g) / math.sqrt(size)
    x = torch.randn(size, size, generator=g)
    for _ in range(units):
        x = torch.tanh(a @ x)
    return float(x.sum())


def _trace_running() -> Any:
    """With ``FORGE_SYNTHETIC_TRACE_DIR`` set, a file named by this process holds the Ray node it runs
    on until training ends, so a test can take that node away mid-candidate."""
    folder = os.environ.get("FORGE_SYNTHETIC_TRACE_DIR")
    if not folder:
        return None
    from pathlib import Path

    try:
        import ray

        node = ray.get_runtime_context().get_node_id() if ray.is_initialized() else "local"
    except ImportError:
        node = "local"
    path = Path(folder) / f"{os.getpid()}.running"
    path.write_text(node)
    return path


def train(
    task: Any,
    reward_source: str,
    init: Checkpoint | None,
    budget: int,
    config: Any,
    *,
    learner: str = "forge-sf",
    prior: "SkillPrior | None" = None,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> CandidateResult:
    """``train_candidate``'s signature. Config (a dict) may set ``work_per_step`` and ``matrix`` size."""
    cfg = dict(config) if isinstance(config, Mapping) else {}
    if "synthetic: raise" in reward_source:
        raise RuntimeError("synthetic reward raised on a state its trial never saw")
    if "synthetic: crash" in reward_source:
        import sys

        print("synthetic learner: simulated segfault", file=sys.stderr, flush=True)
        os._exit(3)
    if "synthetic: hang" in reward_source:
        time.sleep(10_000)
    once = re.search(r"synthetic: lose-worker-once (\S+)", reward_source)
    if once and not os.path.exists(once.group(1)):  # stands in for a machine failure, the first time only
        open(once.group(1), "w").close()
        os._exit(9)
    start = time.perf_counter()
    trace = _trace_running()  # tests of machine failures need to know where a candidate is running
    work = int(cfg.get("work_per_step", 0))
    chunks = 10
    for c in range(chunks):
        _cpu_work(work * budget // chunks, int(cfg.get("matrix", 64)))
        if progress is not None:  # the steps of this chunk, as train_candidate reports its steps
            progress((c + 1) * budget // chunks - c * budget // chunks)
    if trace is not None:
        trace.unlink(missing_ok=True)
    w = weight_of(reward_source)
    skill_in = float(init.tensors["skill"].reshape(-1)[0]) if init is not None else 0.0
    digest = hashlib.sha256(f"{reward_source}|{seed}".encode()).digest()
    noise = (int.from_bytes(digest[:4], "little") / 2**32 - 0.5) * 0.1
    gain = 1.0 - (w - 0.7) ** 2 + noise
    skill = skill_in + 0.5 * gain
    fitness = float("nan") if "synthetic: nan" in reward_source else skill
    ckpt = Checkpoint(
        kind=learner,
        tensors={"skill": np.array([skill], dtype=np.float64), "w": np.array([w], dtype=np.float64)},
        meta={"learner": learner, "budget": int(budget)},
    )
    return CandidateResult(
        fitness=fitness,
        checkpoint=ckpt,
        evaluation={"fitness": fitness, "episode_fitness": [fitness], "mean_length": 1000.0, "mean_env_return": 0.0},
        metrics={"skill_in": skill_in, "gain": gain, "used_prior": prior is not None, "pid": os.getpid()},
        component_stats={"speed": {"mean": w, "min": w, "max": w, "episode_means": [w], "episode_sums": [w * 1000.0]}},
        env_steps=int(budget),
        wall_time_s=time.perf_counter() - start,
    )


@dataclass
class _Usage:
    calls: int = 0
    total_tokens: int = 0

    def to_dict(self) -> dict[str, int]:
        return {"calls": self.calls, "total_tokens": self.total_tokens}


class SyntheticDesigner:
    """A :class:`~forge.designers.base.RewardDesigner` over the one weight ``W``; offline designer over the one weight ``W``: initial draws, log-normal mutation, averaging crossover.

    ``fail`` injects broken rewards: ``"mutations"`` makes every mutation/crossover raise in the
    learner, ``"crash"``/``"hang"`` make them kill or stall it. Every parent it was shown is kept in
    ``seen`` so tests can check what the loop revealed.
    """

    name = "synthetic"

    def __init__(self, fail: str = "none", no_fitness: bool = False) -> None:
        self.fail = fail
        self.no_fitness = no_fitness
        self.usage = _Usage()
        self.seen: list[Any] = []

    def _proposal(self, w: float, operator: str, prompt: str) -> Proposal:
        marker = {"mutations": "synthetic: raise", "crash": "synthetic: crash", "hang": "synthetic: hang"}.get(self.fail, "")
        note = marker if operator != "initial" else ""
        src = reward_source(w, note)
        self.usage.calls += 1
        self.usage.total_tokens += 10
        return Proposal(
            source=src, rationale=f"{operator}: W={w:.4f}", operator=operator,
            messages=[{"role": "user", "content": prompt}], response=f"```python\n{src}```",
            usage={"prompt_tokens": 7, "completion_tokens": 3, "total_tokens": 10},
        )

    def initial(self, task: Any, n: int, seed: int) -> list[Proposal]:
        rng = np.random.default_rng(seed)
        return [self._proposal(float(rng.uniform(-1.0, 2.0)), "initial", "write a reward") for _ in range(n)]

    def _describe(self, parent: Any) -> str:
        fit = "" if parent.fitness is None else f" fitness={parent.fitness:.4f}"
        return f"parent {parent.id}{fit}\n{parent.source}"

    def mutate(self, task: Any, parent: Any, n: int, seed: int) -> list[Proposal]:
        self.seen.append(parent)
        rng = np.random.default_rng(seed)
        w = weight_of(parent.source)
        return [self._proposal(w * float(rng.lognormal(0.0, 0.3)) + float(rng.normal(0, 0.05)), "mutation",
                               "mutate " + self._describe(parent)) for _ in range(n)]

    def crossover(self, task: Any, parents: Sequence[Any], n: int, seed: int) -> list[Proposal]:
        self.seen.extend(parents)
        rng = np.random.default_rng(seed)
        ws = [weight_of(p.source) for p in parents]
        out = []
        for _ in range(n):
            a = float(rng.uniform(0.2, 0.8))
            out.append(self._proposal(a * ws[0] + (1 - a) * ws[-1], "crossover",
                                      "cross " + "\n".join(self._describe(p) for p in parents)))
        return out
