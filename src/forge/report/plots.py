"""Figures for a run, drawn with matplotlib's Agg backend (no display needed) and written as PNG."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence

from forge.io import atomic_write_bytes


def fitness_series(generations: Sequence[Mapping[str, Any]]) -> dict[str, list[float | None]]:
    """Per generation: best and mean fitness of its successful children, and the best so far.

    Failed children are left out of best/mean (their 0 is a placeholder, not a score); a generation
    with no success has ``None`` there, and best-so-far carries the previous value.
    """
    gen, best, mean, so_far = [], [], [], []
    running: float | None = None
    for g in generations:
        gen.append(int(g["generation"]))
        best.append(g.get("best"))
        mean.append(g.get("mean"))
        if g.get("best") is not None:
            running = g["best"] if running is None else max(running, g["best"])
        so_far.append(running)
    return {"generation": gen, "best": best, "mean": mean, "best_so_far": so_far}


def fitness_plot_png(generations: Sequence[Mapping[str, Any]], title: str = "") -> bytes:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    s = fitness_series(generations)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    try:
        def pts(key: str) -> tuple[list[int], list[float]]:
            xs = [x for x, y in zip(s["generation"], s[key]) if y is not None]
            return xs, [y for y in s[key] if y is not None]

        ax.plot(*pts("best_so_far"), "-", color="black", lw=2.2, label="best so far")
        ax.plot(*pts("best"), "o--", color="tab:blue", label="generation best")
        ax.plot(*pts("mean"), "s:", color="tab:orange", label="generation mean")
        for g in generations:  # every child as a faint dot shows the spread
            xs = [g["generation"]] * sum(r.get("error") is None for r in g.get("children", []))
            ys = [r["fitness"] for r in g.get("children", []) if r.get("error") is None]
            ax.scatter(xs, ys, s=8, color="tab:gray", alpha=0.35, zorder=0)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness")
        ax.set_xticks(s["generation"])
        if title:
            ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        return buf.getvalue()
    finally:
        plt.close(fig)


def write_fitness_plot(run_dir: str | Path, out: str | Path | None = None, title: str = "") -> Path:
    from forge.evolution.store import RunStore

    store = RunStore(run_dir)
    path = Path(out) if out else store.root / "fitness.png"
    atomic_write_bytes(path, fitness_plot_png(store.read_generations(), title))
    return path
