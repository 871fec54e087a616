"""Relabel throughput: 100k humanoid transitions under scalar-only and vectorisable rewards.

The quality bar is relabel + skill inference of 100k transitions in under 5 s; the relabel part of
that is measured here, for the two kinds of reward an LLM writes:

* scalar-only programs (``if`` on scalars, ``math`` functions, Python loops over joints), which
  cannot be vectorised and run per row, optionally across worker processes;
* vectorisable programs, which run as one batched call (``leading`` layout for ``obs[..., k]``
  code, ``trailing`` layout for per-step ``obs[k]`` code).

States are real humanoid states from seeded random-action rollouts (``sample_reward_inputs``),
tiled up to the requested row count: stepping Humanoid-v4 100k times takes about a minute here,
and what a relabel costs depends on the code path, not on which real states it sees.

Run: ``python benchmarks/relabel.py`` (options: ``--rows``, ``--real``, ``--repeats``, ``--json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np

from forge.rewards import RewardProgram, sample_reward_inputs
from forge.tasks import get_task

REWARDS = {
    "scalar": '''
import math

def compute_reward(observation):
    height = observation[0]
    vx = observation[22]
    qx, qy = observation[2], observation[3]
    upright = 1.0 - 2.0 * (qx * qx + qy * qy)
    forward = 1.25 * vx if vx > 0 else 2.0 * vx
    healthy = 5.0 if 1.0 <= height <= 2.0 else 0.0
    lateral = math.exp(-abs(observation[23]))
    spin = min(abs(observation[27]), 5.0)
    reward = forward + healthy + 0.5 * upright * lateral - 0.1 * spin
    return reward, {"forward": forward, "healthy": healthy, "upright": upright, "spin": spin}
''',
    "scalar-loops": '''
import math

def compute_reward(observation):
    height = observation[0]
    vx = observation[22]
    forward = 1.25 * vx if vx > 0 else 2.0 * vx
    healthy = 5.0 if 1.0 <= height <= 2.0 else 0.0
    ctrl = 0.0
    for f in observation[269:292]:
        ctrl += f * f
    joints = 0.0
    for v in observation[28:45]:
        joints += math.tanh(abs(v))
    reward = forward + healthy - 1e-3 * ctrl - 0.01 * joints
    return reward, {"forward": forward, "healthy": healthy, "ctrl": ctrl, "joints": joints}
''',
    "vectorised": '''
import numpy as np

def compute_reward(observation):
    vx = observation[..., 22]
    z = observation[..., 0]
    healthy = np.where((z > 1.0) & (z < 2.0), 5.0, 0.0)
    ctrl = 0.1 * np.sum(np.square(observation[..., 269:292]), axis=-1)
    return 1.25 * vx + healthy - ctrl, {"forward": 1.25 * vx, "healthy": healthy, "ctrl": ctrl}
''',
    "per-step-style": '''
import numpy as np

def compute_reward(observation):
    vx = observation[22]
    z = observation[0]
    upright = 1.0 - 2.0 * (observation[2] ** 2 + observation[3] ** 2)
    healthy = 5.0 * np.clip((z - 0.8) / 0.4, 0.0, 1.0)
    return 1.25 * vx + healthy + 0.5 * upright, {"forward": 1.25 * vx, "healthy": healthy, "upright": upright}
''',
}


def _time(fn, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--real", type=int, default=2_000, help="distinct real states to tile up to --rows")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=str, default=None, help="also write the results to this file")
    args = ap.parse_args()

    task = get_task("humanoid-locomotion")
    t = time.perf_counter()
    real = sample_reward_inputs(task, args.real, seed=0)["observation"]
    sample_s = time.perf_counter() - t
    reps = -(-args.rows // len(real))
    batch = {"observation": np.ascontiguousarray(np.tile(real, (reps, 1))[: args.rows])}
    print(f"humanoid-locomotion: {args.real} real states sampled in {sample_s:.1f} s, tiled to {args.rows} rows")
    print(f"cpus available: {len(os.sched_getaffinity(0))}, load average {os.getloadavg()[0]:.1f}, "
          f"python {platform.python_version()}, numpy {np.__version__}")

    results = []
    for name, source in REWARDS.items():
        prog = RewardProgram.from_source(source, task)
        variants = [("auto", prog)]
        if not prog.trial.layout:  # scalar-only: also force one worker and two workers
            variants.append(("1 worker", prog.with_config(workers=1)))
            variants.append(("2 workers", prog.with_config(workers=2, parallel_min_s=0.0)))
        for label, p in variants:
            p.relabel({"observation": batch["observation"][:100]})  # settle the layout on a small batch
            times = _time(lambda: p.relabel(batch), args.repeats)
            rewards, comps = p.relabel(batch)
            check = np.array([p({"observation": batch["observation"][i]})[0] for i in range(0, args.rows, 997)])
            assert np.allclose(rewards[::997], check, rtol=1e-4, atol=1e-5), f"{name}: relabel disagrees with per-step calls"
            row = {
                "reward": name,
                "variant": label,
                "mode": p.last_relabel_mode,
                "rows": args.rows,
                "best_s": min(times),
                "median_s": statistics.median(times),
                "rows_per_s": args.rows / min(times),
            }
            results.append(row)
            print(f"{name:15s} {label:9s} {row['mode']:18s} best {row['best_s']:.3f} s  median {row['median_s']:.3f} s"
                  f"  ({row['rows_per_s'] / 1e3:.0f}k rows/s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
