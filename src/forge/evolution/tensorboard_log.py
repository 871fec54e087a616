"""Training curves as TensorBoard event files in the run directory: ``tensorboard --logdir RUN``.

* ``RUN/tensorboard/<id>/``: one individual's curves against its own env steps: the FORGE learner's
  psi / residual / actor losses, Q TD error, steps per second, episode returns and every z* refit
  (R^2, |z*|, intercept); SB3 SAC's actor and critic losses, entropy coefficient and episode returns;
  and the individual's fitness at its last step.
* ``RUN/tensorboard/evolution/``: best, mean and cumulative-best fitness per generation, and the
  cumulative best against the run's env steps.

They are written by the process that records results (never by a Ray worker, which may sit on
another machine), from the metrics the individual already returned. Each event file is written
whole under a temporary name and then renamed, so a kill leaves no half-written file, and a resumed
run writes only what is new (one file per individual, one per generation).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping

Scalar = tuple[str, float, int]  # tag, value, step

FORGE_CURVE_TAGS = {"psi_loss": "loss/psi", "residual_loss": "loss/residual", "actor_loss": "loss/actor",
                    "q_td_error": "loss/q_td_error", "steps_per_s": "speed/env_steps_per_s"}
SAC_CHUNK_TAGS = {"actor_loss": "loss/actor", "critic_loss": "loss/critic", "ent_coef": "sac/ent_coef",
                  "mean_episode_return": "episode/mean_return"}
SKILL_FIT_TAGS = ("r2", "z_norm", "bias", "r2_task_states", "r2_task_fit")  # as skill/<name>; the last two where
# the task names its own states (TaskSpec.task_states)


def candidate_scalars(metrics: Mapping[str, Any], fitness: float | None, env_steps: int) -> list[Scalar]:
    """The scalars of one individual's metrics (either learner), as (tag, value, env step)."""
    out: list[Scalar] = []
    for row in metrics.get("curve") or []:
        out += _row(row, FORGE_CURVE_TAGS)
    for ep in metrics.get("episodes") or []:
        if isinstance(ep, Mapping) and ep.get("return") is not None:
            out.append(("episode/return", float(ep["return"]), int(ep["env_steps"])))
    for fit in metrics.get("skill_fits") or []:
        step = int(fit.get("env_steps", 0))
        out += [(f"skill/{k}", float(fit[k]), step) for k in SKILL_FIT_TAGS if fit.get(k) is not None]
    for row in metrics.get("chunks") or []:
        out += _row(row, SAC_CHUNK_TAGS)
    if fitness is not None:
        out.append(("fitness", float(fitness), int(env_steps)))
    return out


def generation_scalars(summary: Mapping[str, Any], env_steps: int) -> list[Scalar]:
    g = int(summary["generation"])
    out = [(f"fitness/{k}", float(summary[k]), g) for k in ("best", "mean", "best_so_far") if summary.get(k) is not None]
    if summary.get("best_so_far") is not None:
        out.append(("fitness/best_so_far_vs_env_steps", float(summary["best_so_far"]), int(env_steps)))
    return out


def write_scalars(folder: str | Path, name: str, scalars: Iterable[Scalar]) -> Path | None:
    """Write one complete event file ``folder/events.out.tfevents.<name>``; None when TensorBoard is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is a dependency; an install without it simply gets no event files
        return None
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"events.out.tfevents.{name}"
    tmp = Path(tempfile.mkdtemp(prefix=".tb-", dir=folder))
    try:
        writer = SummaryWriter(log_dir=str(tmp))
        for tag, value, step in scalars:
            writer.add_scalar(tag, value, global_step=step)
        writer.close()
        written = sorted(tmp.glob("events.out.tfevents.*"))
        if written:
            os.replace(written[0], final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def write_candidate(run_root: str | Path, ident: str, metrics: Mapping[str, Any], fitness: float | None, env_steps: int) -> Path | None:
    return write_scalars(Path(run_root) / "tensorboard" / ident, ident, candidate_scalars(metrics, fitness, env_steps))


def write_generation(run_root: str | Path, summary: Mapping[str, Any], env_steps: int) -> Path | None:
    g = int(summary["generation"])
    return write_scalars(Path(run_root) / "tensorboard" / "evolution", f"g{g:03d}", generation_scalars(summary, env_steps))


def _row(row: Mapping[str, Any], tags: Mapping[str, str]) -> list[Scalar]:
    step = int(row.get("env_steps", 0))
    return [(tag, float(row[key]), step) for key, tag in tags.items() if row.get(key) is not None]
