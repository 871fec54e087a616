"""Figures for a run, drawn with matplotlib's Agg backend (no display needed), as PNG and SVG."""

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


def pyplot():
    """matplotlib's pyplot on the Agg backend: figures render without a display."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def encode_figure(fig: Any, formats: Sequence[str] = ("png", "svg")) -> dict[str, bytes]:
    """The figure in each format (PNG for pages, SVG for papers), then closed."""
    out = {}
    try:
        fig.tight_layout()
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt)
            out[fmt] = buf.getvalue()
    finally:
        pyplot().close(fig)
    return out


def fitness_figure(generations: Sequence[Mapping[str, Any]], title: str = "") -> dict[str, bytes]:
    plt = pyplot()
    s = fitness_series(generations)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)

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
    return encode_figure(fig)


def fitness_plot_png(generations: Sequence[Mapping[str, Any]], title: str = "") -> bytes:
    return fitness_figure(generations, title)["png"]


def write_figure(images: Mapping[str, bytes], stem: str | Path) -> dict[str, Path]:
    """Write ``stem.png``, ``stem.svg``, ... atomically; return the paths by format."""
    stem = Path(stem)
    return {fmt: atomic_write_bytes(stem.with_suffix(f".{fmt}"), data) for fmt, data in images.items()}


def write_fitness_plot(run_dir: str | Path, out: str | Path | None = None, title: str = "") -> Path:
    """``fitness.png`` and ``fitness.svg`` of a run; returns the PNG's path."""
    from forge.evolution.store import RunStore

    store = RunStore(run_dir)
    path = Path(out) if out else store.root / "fitness.png"
    return write_figure(fitness_figure(store.read_generations(), title), path)["png"]
