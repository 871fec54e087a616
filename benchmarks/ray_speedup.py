"""Serial vs Ray executor on CPU-bound candidates: the speed-up of candidate evaluation with N workers.

Each candidate holds one core (torch threads = 1 in both executors, so the comparison is workers,
not threads). Timed: ``executor.run(jobs)`` from submission to the last result, i.e. worker start-up,
dispatch, training and the return of checkpoint bytes; Ray's own start (``ray.init``) is excluded
because a run pays it once, not per generation.

    python benchmarks/ray_speedup.py --workers 2 --candidates 8 --seconds 3 [--trainer real [--prior DIR]] [--cluster] [--append]

``--trainer synthetic`` (default) burns float32 matmuls (forge.testing.synthetic); ``--trainer real``
trains real candidates on cheetah-run: SB3 SAC (REvolve-auto's learner, no prior), or with
``--prior DIR`` FORGE's own learner fine-tuning that prior (serial loads it from disk in its worker,
Ray puts it in the object store once). ``--cluster`` runs the Ray side on a local multi-node cluster
(``ray.cluster_utils.Cluster``, one node of one CPU per worker) instead of one node with N CPUs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path


def calibrate(seconds: float) -> int:
    """Work units (per env step) that make one synthetic candidate of 100 steps take ``seconds`` on one thread."""
    import torch

    from forge.testing.synthetic import _cpu_work

    torch.set_num_threads(1)
    _cpu_work(200, 64)
    t = time.perf_counter()
    _cpu_work(2000, 64)
    per_unit = (time.perf_counter() - t) / 2000
    return max(1, int(seconds / per_unit / 100))


work = 1


def jobs_for(args: argparse.Namespace) -> tuple[list, str]:
    from forge.adapt import AdaptConfig
    from forge.execution import CandidateJob
    from forge.testing.synthetic import TRAINER, reward_source

    global work
    if args.trainer == "synthetic":
        work = calibrate(args.seconds)
        jobs = [CandidateJob(id=f"c{i}", task="cheetah-run", reward_source=reward_source(0.1 * i), budget=100,
                             learner="forge-sf", seed=i, adapt_config=AdaptConfig(),
                             trainer_options={"work_per_step": work}, uses_prior=False)
                for i in range(args.candidates)]
        return jobs, TRAINER

    src = reward_source(1.0)
    cfg = AdaptConfig.from_preset("cpu", sac_learning_starts=200, eval_episodes=1, sac_chunk=500)
    learner = "forge-sf" if args.prior else "sb3-sac"
    jobs = [CandidateJob(id=f"c{i}", task="cheetah-run", reward_source=src, budget=args.budget, learner=learner,
                         seed=i, adapt_config=cfg, uses_prior=bool(args.prior)) for i in range(args.candidates)]
    return jobs, "forge.adapt:train_candidate"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=3.0, help="synthetic: CPU seconds per candidate")
    ap.add_argument("--budget", type=int, default=1000, help="real: env steps per candidate")
    ap.add_argument("--trainer", choices=("synthetic", "real"), default="synthetic")
    ap.add_argument("--prior", default=None, help="real: fine-tune this prior with FORGE's learner (else SB3 SAC)")
    ap.add_argument("--cluster", action="store_true", help="Ray side on a local cluster of N one-CPU nodes")
    ap.add_argument("--append", action="store_true", help="append the result to benchmarks/RESULTS.md")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from forge.execution import SerialExecutor
    from forge.execution.ray_executor import RayExecutor

    jobs, trainer = jobs_for(args)
    results: dict[str, dict] = {}
    busy: dict[str, list[float]] = {}  # each candidate's own training time, as its learner measured it

    serial = SerialExecutor(trainer, args.prior, torch_threads=1)
    if args.trainer == "synthetic":  # start the worker process first, as for Ray below
        serial.run([dataclasses.replace(jobs[0], id="warm", budget=1, trainer_options={})], lambda j, r: None)
    t = time.perf_counter()
    serial.run(jobs, lambda j, r: (results.setdefault("serial", {}).__setitem__(j.id, r.fitness),
                                   busy.setdefault("serial", []).append(r.wall_time_s)))
    t_serial = time.perf_counter() - t
    serial.close()

    import ray

    cluster = None
    if args.cluster:
        from ray.cluster_utils import Cluster

        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        for _ in range(args.workers - 1):
            cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, log_to_driver=False)
    else:
        ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
    try:
        ex = RayExecutor(trainer, args.prior, num_cpus=1, torch_threads=1)
        # each warm-up task lasts ~1 s so that every worker process starts (and imports torch) now;
        # instant ones would all land on the first worker and leave a cold start inside the timing
        warm = [dataclasses.replace(jobs[0], id=f"warm{i}", trainer_options={"work_per_step": max(1, work // 3)})
                for i in range(args.workers)]
        if args.trainer == "synthetic":
            ex.run(warm, lambda j, r: None)  # start the worker processes, as a run's first generation does
        t = time.perf_counter()
        ex.run(jobs, lambda j, r: (results.setdefault("ray", {}).__setitem__(j.id, r.fitness),
                                   busy.setdefault("ray", []).append(r.wall_time_s)))
        t_ray = time.perf_counter() - t
        ex.close()
    finally:
        ray.shutdown()
        if cluster is not None:
            cluster.shutdown()

    same = results["serial"] == results["ray"]
    speedup = t_serial / t_ray
    summary = {
        "trainer": args.trainer, "learner": jobs[0].learner, "cluster": args.cluster,
        "workers": args.workers, "candidates": args.candidates,
        "serial_s": round(t_serial, 2), "ray_s": round(t_ray, 2), "speedup": round(speedup, 2),
        "target": round(0.85 * args.workers, 2), "identical_fitness": same,
        "mean_candidate_s": {k: round(sum(v) / len(v), 2) for k, v in busy.items()},
        "load_avg_1m": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(), "python": platform.python_version(),
    }
    print(json.dumps(summary, indent=2))
    if args.append:
        cmd = "python benchmarks/ray_speedup.py " + " ".join(
            f"--{k} {v}" for k, v in (("workers", args.workers), ("candidates", args.candidates),
                                      ("seconds", args.seconds), ("budget", args.budget), ("trainer", args.trainer))
        ) + (f" --prior {args.prior}" if args.prior else "") + (" --cluster" if args.cluster else "") + " --append"
        path = Path(__file__).with_name("RESULTS.md")
        text = path.read_text() if path.exists() else "# Benchmark results\n"
        header = "## Ray executor speed-up"
        if header not in text:
            text = text.rstrip("\n") + ("\n\n## Ray executor speed-up (serial vs Ray, candidate evaluation)\n\n"
                     "Each candidate holds one core (torch threads 1) under both executors; timed from submission "
                     "to the last result, Ray start-up excluded. Target: speed-up >= 0.85 x workers.\n")
        start = text.index(header)
        nxt = text.find("\n## ", start + len(header))
        end = len(text) if nxt < 0 else nxt + 1  # our lines go at the end of our own section
        line = (f"- {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, `{cmd}`: serial {summary['serial_s']} s, "
                 f"ray {summary['ray_s']} s, **speed-up {summary['speedup']}x** with {args.workers} workers "
                 f"({args.candidates} candidates, {args.trainer} trainer, learner {jobs[0].learner}"
                 f"{', local two-node cluster' if args.cluster else ''}; identical fitness: {same}; "
                 f"1-min load average at the end {summary['load_avg_1m']} on {summary['cpus']} CPUs)\n")
        body = text[:end].rstrip("\n") + "\n" + line + ("\n" + text[end:] if text[end:] else "")
        from forge.io import atomic_write_text

        atomic_write_text(path, body)


if __name__ == "__main__":
    main()
