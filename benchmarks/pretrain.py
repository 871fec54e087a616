"""Pretraining throughput: HILP + SF gradient steps/s per preset, and RND exploration env steps/s.

Usage (what RESULTS.md records):

    python benchmarks/pretrain.py --presets cpu paper --steps cpu=300 paper=100 --explore-updates 1000
    python benchmarks/pretrain.py --presets cpu --threads 1 2 --explore-updates 0   # thread counts side by side

Gradient-step speed does not depend on what the buffer contains, so the training benchmark uses a
cheetah buffer of uniform-random actions (fast to collect); exploration is timed on the cheetah with
the preset's TD3 + RND updates running (i.e. after the random seed steps). Prints one JSON object and
a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from forge.prior import PriorConfig, explore
from forge.prior.pretrain import PriorTrainer, set_threads


def random_buffer(steps: int):
    cfg = PriorConfig.from_preset("cpu", **{"explore.steps": steps, "explore.seed_steps": steps})
    buf, _ = explore("cheetah", cfg, progress=False, device="cpu")
    return buf


def time_training(buf, preset: str, steps: int, warmup: int = 10) -> dict:
    cfg = PriorConfig.from_preset(preset, cov_samples=min(10_000, len(buf)))
    device = cfg.resolved_device()
    trainer = PriorTrainer(buf, cfg, np.zeros(6, np.float32), np.ones(6, np.float32), device)
    for _ in range(warmup):
        trainer.step()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        out = trainer.step()
    float(out["sf_loss"])  # wait for the device
    wall = time.perf_counter() - t0
    return {"preset": preset, "device": device, "hidden": cfg.hidden_dim, "batch": cfg.batch_size, "grad_steps": steps,
            "wall_s": round(wall, 2), "grad_steps_per_s": round(steps / wall, 1)}


def time_exploration(updates: int, preset: str = "cpu") -> dict:
    base = PriorConfig.from_preset(preset)
    cfg = base.replace(**{"explore.seed_steps": 1000, "explore.steps": 1000 + updates * base.explore.update_every})
    t0 = time.perf_counter()
    _, summary = explore("cheetah", cfg, progress=False)
    wall = time.perf_counter() - t0
    learn = cfg.explore.steps - cfg.explore.seed_steps
    return {"preset": preset, "env_steps": cfg.explore.steps, "agent_updates": summary["agent_updates"],
            "update_every": cfg.explore.update_every, "wall_s": round(wall, 2),
            "env_steps_per_s_overall": round(cfg.explore.steps / wall, 1),
            "note": f"{learn} of the steps run TD3 + RND updates"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--steps", nargs="*", default=["cpu=300", "paper=100"], help="preset=N gradient steps to time")
    ap.add_argument("--explore-updates", type=int, default=1000, help="0 skips the exploration benchmark")
    ap.add_argument("--buffer-steps", type=int, default=5000)
    ap.add_argument("--threads", type=int, nargs="+", default=[PriorConfig().threads],
                    help="torch thread counts to time the training with, one after another (0: the load's rule)")
    args = ap.parse_args()
    steps = {k: int(v) for k, v in (s.split("=") for s in args.steps)}
    set_threads(PriorConfig(threads=args.threads[0]))
    buf = random_buffer(args.buffer_steps)
    result = {"machine": platform.processor() or platform.machine(), "torch": torch.__version__,
              "load_avg_1m_at_start": os.getloadavg()[0], "train": [], "explore": None}
    for asked in args.threads:
        threads = set_threads(PriorConfig(threads=asked))
        for preset in args.presets:
            result["train"].append(dict(time_training(buf, preset, steps.get(preset, 100)), threads=threads))
    if args.explore_updates:
        result["explore"] = dict(time_exploration(args.explore_updates), threads=set_threads(PriorConfig(threads=args.threads[0])))
    result["load_avg_1m_at_end"] = os.getloadavg()[0]
    print(json.dumps(result, indent=2))
    print("\n| preset | device | torch threads | hidden | batch | grad steps timed | grad steps/s |\n"
          "|---|---|---|---|---|---|---|")
    for r in result["train"]:
        print(f"| {r['preset']} | {r['device']} | {r['threads']} | {r['hidden']} | {r['batch']} | {r['grad_steps']} "
              f"| {r['grad_steps_per_s']} |")
    if result["explore"]:
        e = result["explore"]
        print(f"\nexploration ({e['preset']}): {e['env_steps']} env steps, {e['agent_updates']} TD3+RND updates, "
              f"{e['env_steps_per_s_overall']} env steps/s overall ({e['note']})")


if __name__ == "__main__":
    main()
