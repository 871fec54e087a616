"""What a prior's buffer covers: the reference paper's appendix-C table for our buffers.

Per episode source (``rnd``, ``expert``) and in total: episodes, transitions, successes and the
embodiment's headline extreme. Success definitions:

- adroit: the episode reaches a door hinge angle >= 1.35 rad (the task's success condition);
- humanoid: the episode *stood up*: it started low (torso below 0.5 m, a supine start) and reached a
  torso height >= 1.2 m (upright standing is about 1.4 m); upright starts never count, whatever
  they do. The max torso height over all episodes is reported too;
- cheetah: no success state; the max forward velocity is reported.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from forge.prior.buffer import EpisodeBuffer

DOOR_OPEN_RAD = 1.35
HUMANOID_UP_M = 1.2
HUMANOID_LOW_START_M = 0.5


def _per_episode(buffer: EpisodeBuffer, embodiment: str) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """(success per episode or None, name -> per-episode max of the headline quantities)."""
    nxt = buffer.next_observations
    eps = buffer.episodes()
    starts = np.asarray([e.start for e in eps], np.int64)

    def ep_max(x: np.ndarray) -> np.ndarray:
        if len(eps) == 0:
            return np.zeros(0)
        return np.maximum.reduceat(np.asarray(x, np.float64), starts)

    if embodiment == "adroit":
        fields = buffer.fields
        hinge = fields["door_hinge"] if "door_hinge" in fields else nxt[:, 28]
        hinge = np.where(np.isfinite(hinge), hinge, nxt[:, 28])
        m = ep_max(hinge)
        return m >= DOOR_OPEN_RAD, {"max_door_hinge": m}
    if embodiment == "humanoid":
        m = ep_max(nxt[:, 0])
        start = np.asarray(buffer.observations[starts, 0]) if len(eps) else np.zeros(0)
        return (m >= HUMANOID_UP_M) & (start < HUMANOID_LOW_START_M), {"max_torso_height": m}
    if embodiment == "cheetah":
        return None, {"max_forward_velocity": ep_max(nxt[:, 8])}
    return None, {}


def coverage(buffer: EpisodeBuffer, embodiment: str) -> dict[str, Any]:
    """Rows per source plus ``all``; JSON-ready."""
    success, extremes = _per_episode(buffer, embodiment)
    eps = buffer.episodes()
    sources = np.asarray([e.source for e in eps])
    lengths = np.asarray([e.length for e in eps], np.int64)
    ended = np.asarray([bool(buffer.terminated[e.stop - 1]) for e in eps], bool)  # by the env: a fall, a goal
    rows: dict[str, dict[str, Any]] = {}
    for name in [*sorted(set(sources.tolist())), "all"]:
        sel = np.ones(len(eps), bool) if name == "all" else sources == name
        row: dict[str, Any] = {"episodes": int(sel.sum()), "transitions": int(lengths[sel].sum()),
                               "terminated": int(ended[sel].sum())}
        row["successes"] = None if success is None else int(success[sel].sum())
        for k, v in extremes.items():
            row[k] = float(v[sel].max()) if sel.any() else None
        rows[name] = row
    return {"embodiment": embodiment, "sources": rows}


def prior_coverage(prior_dir: str | Path) -> dict[str, Any]:
    """Coverage of a prior directory's buffer (reads only the manifest and the memory-mapped buffer)."""
    from forge.io import read_json
    from forge.prior.artifact import MANIFEST, PriorNotFoundError

    prior_dir = Path(prior_dir)
    if not (prior_dir / MANIFEST).is_file():
        raise PriorNotFoundError(
            f"{prior_dir} holds no skill prior (no {MANIFEST}); create one with `forge pretrain --embodiment E --out {prior_dir}`"
        )
    m = read_json(prior_dir / MANIFEST)
    buf = EpisodeBuffer.load(prior_dir / m.get("buffer", "buffer"), mmap=True)
    out = coverage(buf, m["embodiment"])
    out["prior"] = str(prior_dir)
    out["buffer_variant"] = m.get("buffer_variant")
    out["health"] = m.get("health")  # None: made before pretraining checked its own health
    out["exploration"] = buf.meta.get("explore")  # the exploration's summary; None for a buffer without one
    out["phi_input_columns"] = m.get("phi_input_columns")  # None: φ reads every column (or made before the setting)
    out["obs_dim"], out["observation_layout"] = m.get("obs_dim"), m.get("observation_layout") or {}
    out["software"] = m.get("software")  # None: made before priors recorded it
    out["earlier_software"] = m.get("earlier_software", [])  # a resumed pretraining's earlier softwares
    return out


def software_line(record: dict[str, Any] | None, earlier: list[dict[str, Any]] | None = None) -> str:
    """One line on what made the prior (``forge coverage`` prints it under the table); a pretraining
    resumed under other software names what began it too, since its buffer holds that software's steps."""
    from forge.software import software_text

    line = f"made with: {software_text(record)}"
    if earlier:
        line += "; begun under " + ", then ".join(software_text(r) for r in earlier)
    return line


def exploration_line(summary: dict[str, Any] | None) -> str:
    """One line on how the RND exploration went (``forge coverage`` prints it under the table): its
    steps and episodes, and what its restarts and novelty cuts did where they were on."""
    if not summary:
        return "exploration: no summary recorded (a buffer from demonstrations only, or an older prior)"
    facts = [f"{summary['env_steps']:,} env steps in {summary['episodes']:,} episodes"]
    if summary.get("wall_time_s"):
        facts[0] += f" ({summary['wall_time_s'] / 60:.1f} min)"
    if "restarts" in summary:
        longest = summary.get("longest_run")
        facts.append(f"{summary['restarts']:,} restarts from stored states"
                     + (f", longest run since a reset {longest:,} steps" if longest is not None else ""))
    if "novelty_cuts" in summary:
        facts.append(f"{summary['novelty_cuts']:,} episodes cut by novelty")
    return "exploration: " + "; ".join(facts)


def features_line(columns: list[int] | None, obs_dim: int | None, layout: dict[str, list[int]]) -> str:
    """One line on what φ reads (``forge coverage`` prints it under the table): the whole observation,
    or so many of its columns, with the names of the layout's slices they cover whole."""
    if columns is None:
        return f"features: phi reads the whole observation ({obs_dim} columns)" if obs_dim else "features: phi reads the whole observation"
    chosen = set(columns)
    slices = sorted(layout.items(), key=lambda item: tuple(item[1]))  # in column order (a manifest's keys are sorted)
    whole = [name for name, (a, b) in slices if b > a and chosen.issuperset(range(a, b))]
    covered = len({c for name in whole for c in range(*layout[name])})  # slices of a layout may overlap
    named = ", ".join(whole) + (f" and {len(columns) - covered} more" if whole and covered < len(columns) else "")
    return f"features: phi reads {len(columns)} of {obs_dim} observation columns" + (f" ({named})" if whole else "")


def health_line(health: dict[str, Any] | None) -> str:
    """One line on how the pretraining went (``forge coverage`` prints it under the table)."""
    if not health:
        return "health: not recorded (this prior was made before pretraining checked its own health)"
    growth = health.get("phi_loss_growth")
    facts = (f"phi loss {growth:.1f}x its first logged value" if growth is not None else "no phi loss logged",
             f"lowest mean value {health['lowest_v_mean']:.1f} (bound {health['value_floor']:.1f})"
             if health.get("lowest_v_mean") is not None else "no value logged")
    if health.get("healthy"):
        return f"health: healthy ({'; '.join(facts)})"
    return f"health: UNHEALTHY: {'; '.join(health.get('problems') or [])} ({'; '.join(facts)})"
