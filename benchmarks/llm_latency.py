"""How much of an LLM's latency a run hides: the quickstart with a slow LLM against the offline designer.

A loopback OpenAI-compatible server (:mod:`forge.designers.loopback`) answers every chat request after
``--delay`` seconds with a valid cheetah reward (its speed weight a hash of the request, so children
differ). The same quickstart
settings then run twice on this machine, one after the other: with the offline ``mutate`` designer,
and with ``FORGE_LLM_BASE_URL`` pointing at the server. The LLM run waits for at least one reply per
generation (a generation's rewards depend on the one before), so its floor is the offline run plus
``generations x delay``; what the run hides is every reply beyond that first one per generation.

Usage (what benchmarks/RESULTS.md records):

    python benchmarks/llm_latency.py --delay 20 --out /tmp/llm-latency            # the real quickstart
    python benchmarks/llm_latency.py --delay 20 --synthetic --out /tmp/llm-lat     # the loop only, in seconds

``--synthetic`` runs the quickstart's shape (3 generations of 4, two at a time on Ray) with the
synthetic trainer (``work_per_step`` sets its cost), to see the overlap without a simulator.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from forge.designers.loopback import LoopbackChatServer

def run_quickstart(out: Path, env: dict[str, str]) -> float:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "forge.cli", "quickstart", "--out", str(out)], env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"quickstart failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return time.monotonic() - t0


def run_synthetic(out: Path, llm_url: str | None, work_per_step: int) -> float:
    from forge.evolution import build_run_config, run_evolution
    from forge.quickstart import QuickstartSettings

    s = QuickstartSettings()
    overrides = ["trainer=forge.testing.synthetic:train", f"adapt.work_per_step={work_per_step}"]
    if llm_url:
        overrides += [f"llm.base_url={llm_url}", "llm.model=fake", "llm.api_key=k", "llm.trial=false"]
    config = build_run_config(task=s.task, designer="llm" if llm_url else "synthetic", method="forge-island",
                              generations=s.generations, population=s.population, islands=s.islands,
                              capacity=s.capacity, budget=s.budget, seed=s.seed, executor=s.executor,
                              overrides=overrides)
    t0 = time.monotonic()
    run_evolution(config, out)
    return time.monotonic() - t0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delay", type=float, default=20.0, help="seconds the server takes per reply")
    parser.add_argument("--synthetic", action="store_true", help="the quickstart's shape with the synthetic trainer")
    parser.add_argument("--work-per-step", type=int, default=2, help="synthetic trainer cost (with --synthetic)")
    parser.add_argument("--out", required=True, help="folder for the two run directories (replaced)")
    args = parser.parse_args(argv)

    root = Path(args.out)
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    server = LoopbackChatServer(delay=lambda n: args.delay)
    base_env = {k: v for k, v in os.environ.items() if not k.startswith("FORGE_LLM_")}
    try:
        if args.synthetic:
            offline = run_synthetic(root / "offline", None, args.work_per_step)
            llm = run_synthetic(root / "llm", server.url, args.work_per_step)
        else:
            offline = run_quickstart(root / "offline", base_env)
            llm = run_quickstart(root / "llm", {**base_env, "FORGE_LLM_BASE_URL": server.url, "FORGE_LLM_MODEL": "fake"})
    finally:
        server.close()
    gens = 3
    replies = len(server.requests)
    waiting = sum(went - came for came, went in server.requests)
    print(json.dumps({
        "delay_s": args.delay, "synthetic": args.synthetic, "offline_wall_s": round(offline, 1),
        "llm_wall_s": round(llm, 1), "extra_s": round(llm - offline, 1), "replies": replies,
        "reply_seconds_in_all": round(waiting, 1), "floor_extra_s": gens * args.delay,
    }, indent=2))


if __name__ == "__main__":
    main()
