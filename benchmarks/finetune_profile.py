"""Where the fine-tuning update's time goes, next to SB3 SAC's, at equal network size.

For one task it reports, for FORGE's update (psi twin TD step, target actor + target twin, actor
step every 2nd update) and for one SB3 SAC gradient step (2x256, batch 256):
- matmul FLOPs per update (``torch.utils.flop_counter``), forward and backward;
- wall time per update, best of three runs of 200 updates;
- the loop's cost per env step outside the update (FORGE, updates switched off);
- FORGE's top operators by self CPU time (``torch.profiler``).

Usage (what RESULTS.md records):

    OMP_NUM_THREADS=1 python benchmarks/finetune_profile.py --task cheetah-run

The untrained prior and random online rows are enough: the arithmetic does not depend on what the
weights have learned.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from forge.adapt import AdaptConfig
from forge.adapt.bench import bench_reward_source, untrained_prior
from forge.adapt.finetune import OnlineBuffer, SFFineTuner, UpdateStats
from forge.adapt.reward_env import CandidateReward
from forge.rewards import RewardProgram
from forge.tasks import get_task


def best_ms(step, n: int = 200, repeats: int = 3) -> float:
    for _ in range(20):
        step()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            step()
        best = min(best, (time.perf_counter() - start) / n)
    return best * 1e3


def forge_tuner(task):
    prior = untrained_prior(task, rows=2000)
    reward = CandidateReward(task, RewardProgram.from_source(bench_reward_source(task), task))
    return SFFineTuner(prior, task, reward, AdaptConfig.from_preset("cpu", initial_policy="prior"))


def random_online(tuner: SFFineTuner, task, rows: int = 5000) -> OnlineBuffer:
    online = OnlineBuffer(rows, task.obs_dim, task.act_dim, tuner.d, "cpu")
    for name in ("obs", "next_obs", "action", "phi_next", "reward"):
        getattr(online, name).normal_()
    online.action.clamp_(-1.0, 1.0)
    online.not_done.fill_(1.0)
    online.added = rows  # a ring written full once: every row is data
    return online


def sb3_model(task):
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", task.make_env(), batch_size=256, learning_starts=0, verbose=0, device="cpu",
                policy_kwargs={"net_arch": [256, 256]})
    model.learn(300)  # fills the replay buffer and builds the optimisers
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cheetah-run")
    parser.add_argument("--top", type=int, default=10)
    args = parser.parse_args()
    task = get_task(args.task)
    tuner = forge_tuner(task)
    online = random_online(tuner, task)
    stats = UpdateStats("cpu")
    forge_step = lambda: tuner.update(online, stats)  # noqa: E731
    model = sb3_model(task)
    sac_step = lambda: model.train(gradient_steps=1, batch_size=256)  # noqa: E731

    with FlopCounterMode(display=False) as counter:
        forge_step()
        forge_step()  # the actor trains every 2nd update: count a pair
    forge_mflop = counter.get_total_flops() / 2 / 1e6
    with FlopCounterMode(display=False) as counter:
        sac_step()
    sac_mflop = counter.get_total_flops() / 1e6

    result = {
        "task": task.name,
        "torch_threads": torch.get_num_threads(),
        "forge_mflop_per_update": forge_mflop,
        "sb3_mflop_per_update": sac_mflop,
        "forge_ms_per_update": best_ms(forge_step),
        "sb3_ms_per_update": best_ms(sac_step),
    }
    no_update = forge_tuner(task)
    no_update.update = lambda online, stats: None  # the loop alone: env step, acting, features, buffer
    start = time.perf_counter()
    no_update.train(2000)
    result["forge_loop_ms_per_step_without_updates"] = (time.perf_counter() - start) / 2000 * 1e3
    result["gflops_forge"] = forge_mflop / result["forge_ms_per_update"]
    print(json.dumps(result, indent=2))

    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(100):
            forge_step()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.top))


if __name__ == "__main__":
    main()
