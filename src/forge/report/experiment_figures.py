"""Figures of an experiment across seeds: each returns ``{"png": bytes, "svg": bytes}``.

* cumulative best fitness per generation: IQM over seeds with its 95 % bootstrap band, and the
  per-generation maximum dashed (a search that peaks and then only finds worse rewards shows here);
* cumulative best fitness against env steps, pretraining included, one thin line per seed;
* final score: IQM, mean and median with their intervals, one row per method;
* performance profile: the share of runs above each fitness threshold.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from forge.experiment.stats import Estimate
from forge.report.plots import encode_figure, pyplot

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
           "tab:olive", "tab:cyan")


def colour_of(names: Sequence[str]) -> dict[str, str]:
    return {n: COLOURS[i % len(COLOURS)] for i, n in enumerate(names)}


def generation_figure(
    bands: Mapping[str, Mapping[str, np.ndarray]], peaks: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    title: str = "",
) -> dict[str, bytes]:
    plt = pyplot()
    colours = colour_of(list(bands))
    fig, ax = plt.subplots(figsize=(6.8, 4.2), dpi=110)
    for name, band in bands.items():
        x = np.arange(len(band["iqm"]))
        ax.plot(x, band["iqm"], "-o", color=colours[name], lw=2, ms=4, label=f"{name} (best so far)")
        ax.fill_between(x, band["low"], band["high"], color=colours[name], alpha=0.18, lw=0)
        if peaks and name in peaks:
            ax.plot(x[: len(peaks[name]["iqm"])], peaks[name]["iqm"], "--", color=colours[name], lw=1, alpha=0.8)
    longest = max((len(b["iqm"]) for b in bands.values()), default=0)
    ax.set_xticks(range(longest))
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (IQM over seeds, 95 % CI)")
    ax.set_title(title or "Cumulative best fitness per generation (dashed: best of that generation)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return encode_figure(fig)


def steps_figure(curves: Mapping[str, list[tuple[np.ndarray, np.ndarray]]], title: str = "") -> dict[str, bytes]:
    plt = pyplot()
    colours = colour_of(list(curves))
    fig, ax = plt.subplots(figsize=(6.8, 4.2), dpi=110)
    for name, runs in curves.items():
        for n, (x, y) in enumerate(runs):
            # a one-generation run (e.g. one long SAC training) is a single point: mark it, or it is invisible
            ax.plot(x, y, "-o" if len(x) == 1 else "-", color=colours[name], lw=1.2, ms=5, alpha=0.75,
                    label=name if n == 0 else None)
    ax.set_xlabel("env steps, pretraining included")
    ax.set_ylabel("cumulative best fitness")
    ax.set_title(title or "Cumulative best fitness against env steps (one line per seed)")
    ax.grid(alpha=0.3)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
    ax.legend(fontsize=8, loc="best")
    return encode_figure(fig)


def intervals_figure(estimates: Mapping[str, Mapping[str, Estimate]], title: str = "") -> dict[str, bytes]:
    plt = pyplot()
    names = list(estimates)
    colours = colour_of(names)
    aggregates = ("iqm", "mean", "median")
    fig, axes = plt.subplots(1, 3, figsize=(9.0, 0.6 + 0.45 * max(len(names), 2)), dpi=110, sharey=True)
    for ax, agg in zip(axes, aggregates):
        for i, name in enumerate(names):
            e = estimates[name][agg]
            ax.barh(i, e.high - e.low, left=e.low, height=0.6, color=colours[name], alpha=0.45)
            ax.plot([e.value, e.value], [i - 0.3, i + 0.3], color="black", lw=1.5)
        ax.set_title(agg.upper() if agg == "iqm" else agg, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(names)), names)
    axes[1].set_xlabel(title or "final cumulative best fitness (95 % stratified-bootstrap CI)")
    return encode_figure(fig)


def profile_figure(profiles: Mapping[str, Mapping[str, np.ndarray]], taus: np.ndarray) -> dict[str, bytes]:
    plt = pyplot()
    colours = colour_of(list(profiles))
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for name, p in profiles.items():
        ax.plot(taus, p["profile"], color=colours[name], lw=2, label=name)
        ax.fill_between(taus, p["low"], p["high"], color=colours[name], alpha=0.15, lw=0)
    ax.set_xlabel("fitness threshold τ")
    ax.set_ylabel("fraction of runs with fitness > τ")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Performance profile of the final best fitness")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return encode_figure(fig)
