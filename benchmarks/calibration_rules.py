"""How well each ``forge calibrate`` rule chooses, read on settings measured on many fine-tuning seeds.

A calibration runs each candidate setting on a few seeds (three by default) and stores one choice;
what matters is how the choice then does on the seeds it never saw. Where a prior has two settings
measured on six or twelve seeds, every way of drawing ``--picked`` of them plays the calibration
(the same seeds for every candidate, as ``forge calibrate`` runs them), :func:`forge.studies.calibration.choose`
picks under each rule, and the pick is read on the remaining seeds: their mean, their lowest seed,
and whether they meet the 10K target of benchmarks/RESULTS.md ("One prior per body": at least 1.25x
SB3 SAC's mean and ahead of it by the row's ``lead``, no seed below a quarter of it).

    python benchmarks/calibration_rules.py                   # the measured rows below
    python benchmarks/calibration_rules.py --rows mine.json  # {"prior": {"sac": 0.9, "lead": 0.5,
                                                             #   "settings": {"name": [per seed, ...]}}}

The analysis uses only recorded numbers (no training), so it runs in a second.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
from pathlib import Path
from typing import Any, Mapping, Sequence

from forge.studies.calibration import RULES, Candidate, CandidateSummary, choose

# What several comparisons share, so each is written once: SB3 SAC's twelve-seed means at 10K, and rows.
WALKER_SAC, ANT_SAC = 0.86, 1.08
WALKER_R1_PRESET = [1.62, 1.94, 1.68, 1.50, 2.37, 1.97, 1.33, 2.11, 3.76, 1.60, 1.90, 1.82]
ANT_A0_KEEP_START = [2.33, 4.30, 4.47, 2.33, 3.74, 4.61]
ANT_A2_KEEP_START = [2.54, 2.13, 2.85, 1.66, 2.65, 1.97]

MEASURED: dict[str, dict[str, Any]] = {
    # metres at 10K, five evaluation episodes; RESULTS "Walker2d: n-step returns on twelve seeds of both priors"
    "Walker2d R0": {"sac": WALKER_SAC, "lead": 0.5, "settings": {
        "preset": [1.32, 1.78, 1.74, 2.05, 2.07, 0.23, 1.33, 1.45, 2.21, 1.56, 1.92, 1.50],
        "n-step": [1.80, 1.80, 2.28, 8.36, 1.54, 2.23, 2.17, 1.19, 2.17, 1.46, 1.59, 2.30]}},
    "Walker2d R1": {"sac": WALKER_SAC, "lead": 0.5, "settings": {
        "preset": WALKER_R1_PRESET,
        "n-step": [1.74, 0.92, 1.30, 1.80, 2.51, 2.60, 1.28, 2.53, 3.74, 3.09, 0.97, 3.09]}},
    # keep-start on R1: RESULTS "How the calibration chooses" (a steady setting that does not learn)
    "Walker2d R1 keep-start": {"sac": WALKER_SAC, "lead": 0.5, "settings": {
        "preset": WALKER_R1_PRESET,
        "keep-start": [0.95, 0.92, 0.94, 0.94, 0.92, 0.93, 0.90, 0.93, 0.91, 0.93, 0.94, 0.57]}},
    # metres at 10K, ten evaluation episodes; RESULTS "Ant-v5: each prior's settings chosen by forge calibrate";
    # SB3 SAC on twelve seeds, "How the calibration chooses"
    "Ant A0": {"sac": ANT_SAC, "lead": 0.5, "settings": {
        "preset": [2.33, 1.25, 2.33, 2.33, 1.07, 1.47],
        "keep-start": ANT_A0_KEEP_START}},
    "Ant A2": {"sac": ANT_SAC, "lead": 0.5, "settings": {
        "slower-actor": [7.24, 0.34, 0.24, 6.62, 3.91, 0.86],
        "keep-start": ANT_A2_KEEP_START}},
    # n-step returns (n_step=3) over each prior's steady choice; RESULTS "Ant-v5: n-step returns on the three priors"
    "Ant A0 n-step": {"sac": ANT_SAC, "lead": 0.5, "settings": {
        "keep-start": ANT_A0_KEEP_START,
        "keep-start+n-step": [2.33, 6.00, 3.13, 4.65, 5.01, 5.02]}},
    "Ant A1 n-step": {"sac": ANT_SAC, "lead": 0.5, "settings": {
        "preset": [2.59, 2.88, 2.88, 1.63, 3.58, 1.69],
        "n-step": [0.17, 2.88, 2.88, -3.72, -0.11, 3.22]}},
    "Ant A2 n-step": {"sac": ANT_SAC, "lead": 0.5, "settings": {
        "keep-start": ANT_A2_KEEP_START,
        "keep-start+n-step": [2.28, 2.90, 2.59, 2.46, 3.02, 1.54]}},
    # m/s over the full 1000-step horizon (15 s: 0.5 m is 0.033), ten evaluation episodes;
    # RESULTS "humanoid-locomotion: the prior calibrated with ten evaluation episodes"
    "humanoid T1u1s1": {"sac": 0.021, "lead": 0.5 / 15, "settings": {
        "preset": [0.031, 0.040, 0.034, 0.037, 0.037, 0.032],
        "own-steps": [0.040, 0.017, 0.035, 0.041, 0.036, 0.036]}},
}


def meets_target(seeds: Sequence[float], sac: float, lead: float) -> bool:
    mean = statistics.fmean(seeds)
    return mean >= 1.25 * sac and mean >= sac + lead and min(seeds) >= sac / 4


def play(settings: Mapping[str, Sequence[float]], rule: str, picked: int, sac: float | None = None,
         lead: float = 0.5) -> dict[str, Any]:
    """Every draw of ``picked`` seeds chooses under ``rule``; the pick read on the seeds left over."""
    counts = {len(v) for v in settings.values()}
    if len(counts) != 1:
        raise SystemExit(f"every setting of a prior needs the same seeds, got {sorted(counts)} seeds")
    n = counts.pop()
    if not 1 <= picked < n:
        raise SystemExit(f"--picked must be at least 1 and below the {n} seeds measured")
    names = list(settings)
    picks = dict.fromkeys(names, 0)
    held_mean, held_low, met = [], [], 0
    for draw in itertools.combinations(range(n), picked):
        rest = [i for i in range(n) if i not in draw]
        summaries = [CandidateSummary(Candidate(name), tuple(settings[name][i] for i in draw)) for name in names]
        name = choose(summaries, rule).candidate.name
        picks[name] += 1
        held = [settings[name][i] for i in rest]
        held_mean.append(statistics.fmean(held))
        held_low.append(min(held))
        met += sac is not None and meets_target(held, sac, lead)
    draws = sum(picks.values())
    return {"picks": {k: v / draws for k, v in picks.items()}, "held_out_mean": statistics.fmean(held_mean),
            "held_out_lowest": statistics.fmean(held_low), "meets": None if sac is None else met / draws,
            "draws": draws}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=Path, help="JSON of priors to read instead of the measured rows")
    parser.add_argument("--picked", type=int, default=3, help="seeds a calibration runs per candidate (3)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    rows = json.loads(args.rows.read_text(encoding="utf-8")) if args.rows else MEASURED
    results = {prior: {rule: play(row["settings"], rule, args.picked, row.get("sac"), row.get("lead", 0.5))
                       for rule in RULES} for prior, row in rows.items()}
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"| prior | rule | picks (of every draw of {args.picked} seeds) | held-out mean | held-out lowest seed "
          "| held-out meets the 10K target |")
    print("|---|---|---|---|---|---|")
    for prior, by_rule in results.items():
        for rule, r in by_rule.items():
            picks = ", ".join(f"{k} {100 * v:.0f} %" for k, v in r["picks"].items())
            meets = "" if r["meets"] is None else f"{100 * r['meets']:.0f} %"
            print(f"| {prior} | {rule} | {picks} | {r['held_out_mean']:.3g} | {r['held_out_lowest']:.3g} | {meets} |")


if __name__ == "__main__":
    main()
