"""Per-component statistics of a reward during training, for the designer's next prompt.

An LLM improving a reward needs to know what each term actually did: a term that stayed at zero,
one that dwarfed the others, one that rose as the policy learned. So for every component we keep
its per-episode mean and sum over training and summarise them as ten evenly spaced values (first
episode to last) plus min/mean/max, the compact form the prompts show.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

SUMMARY_POINTS = 10


class ComponentTracker:
    """Accumulates component values step by step (online) or episode by episode (relabeled)."""

    def __init__(self, points: int = SUMMARY_POINTS) -> None:
        if points < 1:
            raise ValueError("points must be at least 1")
        self.points = points
        self._means: dict[str, list[float]] = {}
        self._sums: dict[str, list[float]] = {}
        self._open: dict[str, float] = {}
        self._open_steps = 0
        self.episodes = 0

    def add_step(self, components: Mapping[str, float]) -> None:
        """One step's components; non-finite or non-numeric values count as 0."""
        for name, value in components.items():
            self._open[name] = self._open.get(name, 0.0) + _finite(value)
        self._open_steps += 1

    def end_episode(self) -> None:
        """Close the running episode (a no-op when no step was added since the last close)."""
        if self._open_steps == 0:
            return
        for name, total in self._open.items():
            self._record(name, total / self._open_steps, total)
        self._open = {}
        self._open_steps = 0
        self.episodes += 1

    def add_episode_arrays(self, components: Mapping[str, np.ndarray]) -> None:
        """One whole episode given as per-step arrays (e.g. from relabeling its transitions)."""
        self.end_episode()
        arrays = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in components.items()}
        length = max((len(a) for a in arrays.values()), default=0)
        if length == 0:
            return
        for name, a in arrays.items():
            total = float(np.where(np.isfinite(a), a, 0.0).sum())
            self._record(name, total / length, total)
        self.episodes += 1

    def _record(self, name: str, mean: float, total: float) -> None:
        self._means.setdefault(name, []).append(mean)
        self._sums.setdefault(name, []).append(total)

    def summary(self) -> dict[str, dict[str, Any]]:
        """``{name: {"episode_means", "episode_sums", "min", "mean", "max"}}`` (JSON-ready).

        ``episode_means``/``episode_sums`` hold up to ``points`` evenly spaced episodes, first and
        last included; min/mean/max are over all episode means. Only finished episodes count,
        unless none has finished yet, when the running one is used.
        """
        means, sums = self._means, self._sums
        if not means and self._open_steps:
            means = {k: [v / self._open_steps] for k, v in self._open.items()}
            sums = {k: [v] for k, v in self._open.items()}
        out: dict[str, dict[str, Any]] = {}
        for name in means:
            m = np.asarray(means[name], dtype=np.float64)
            s = np.asarray(sums[name], dtype=np.float64)
            idx = _evenly_spaced(len(m), self.points)
            out[name] = {
                "episode_means": [float(v) for v in m[idx]],
                "episode_sums": [float(v) for v in s[idx]],
                "min": float(m.min()),
                "mean": float(m.mean()),
                "max": float(m.max()),
            }
        return out


def _evenly_spaced(n: int, k: int) -> np.ndarray:
    if n <= k:
        return np.arange(n)
    return np.linspace(0, n - 1, k).round().astype(np.int64)


def _finite(value: Any) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return 0.0
    return f if math.isfinite(f) else 0.0


def _num(v: float) -> str:
    if v == 0:
        return "0"
    return f"{v:.3g}"


def format_component_stats(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """Render :meth:`ComponentTracker.summary` as a few lines of text for an LLM prompt."""
    if not summary:
        return "No reward components were recorded."
    lines = [
        f"Reward components during training (per-episode values at up to {SUMMARY_POINTS} evenly spaced "
        "episodes, first to last):"
    ]
    for name, s in summary.items():
        means = ", ".join(_num(v) for v in s.get("episode_means", []))
        sums = ", ".join(_num(v) for v in s.get("episode_sums", []))
        lines.append(
            f"- {name}: mean per step [{means}] (min {_num(s['min'])}, mean {_num(s['mean'])}, "
            f"max {_num(s['max'])}); episode sum [{sums}]"
        )
    return "\n".join(lines)
