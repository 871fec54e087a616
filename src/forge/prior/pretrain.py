"""Pretraining a skill prior: explore -> expert -> train, each phase resumable.

Phase outputs live in the prior directory: ``explore/`` (the RND buffer), ``expert/`` (demonstrations
turned into a buffer) and finally the artifact itself (``manifest.json`` last). A phase whose
directory is complete (its ``buffer.json`` exists) is skipped on the next call, so a run killed
during training continues from the finished buffers instead of exploring again. Training itself
saves ``train_checkpoint.pt`` every ``checkpoint_every`` gradient steps and when Ctrl-C or SIGTERM
stops it (at a step boundary), and exploration saves ``explore/partial/`` every ``checkpoint_every``
env steps (at the next episode end) and on those signals; both continue from there bit for bit, and
each checkpoint is deleted once its phase's output is written.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from forge.errors import ForgeError, Interrupted
from forge.io import atomic_torch_save, atomic_write_json, atomic_write_text, read_json
from forge.prior.artifact import MANIFEST, SkillPrior
from forge.prior.buffer import EpisodeBuffer, TorchTransitions
from forge.prior.config import (BUFFER_VARIANTS, PriorConfig, changed_settings, exploration_settings, input_columns,
                                 stored_settings)
from forge.prior.exploration import explore
from forge.prior.health import HealthMonitor
from forge.prior.hilp import HILP
from forge.prior.progress import ProgressBar
from forge.prior.sf import SFAgent
from forge.prior.recording import unit_action_scale
from forge.software import software, software_changes
from forge.stopping import stopped_by, stops_between_steps

log = logging.getLogger(__name__)

EXPLORE_DIR = "explore"
EXPLORE_PARTIAL = "partial"
"""Inside ``explore/``: the exploration saved part-way (episode chunks and the learners' state)."""
EXPERT_DIR = "expert"
RUN_FILE = "pretrain.json"
METRICS_FILE = "train_metrics.jsonl"
TRAIN_CHECKPOINT = "train_checkpoint.pt"
CHECKPOINT_EVERY = 10_000
RESUMABLE_CHANGES = ("device", "threads", "train_steps")
"""Settings a checkpointed training may continue under: where it runs, and how long it goes on."""


def set_threads(config: PriorConfig) -> int:
    """``config.threads`` (default 1), or with 0 the cores this process may use minus those already busy.

    The count is fixed by default because it changes the numbers: on Walker2d, 8,000 exploration steps
    with two threads gave 379 episodes and with one 376 (docs/prior.md), so a count read from the load
    would make one recorded command give different priors on a busy and on a quiet machine, and the
    priors the project records were made with one. What it costs: on the idle 2-core box two threads
    ran the `cpu` preset's gradient steps 1.3-1.6x and its exploration 1.25x faster
    (benchmarks/RESULTS.md), so `--set threads=2` is the faster choice on a machine of one's own; under
    load (average 3-4 from other jobs) two gave 4-20 steps/s where one gave a steady 42-50, because an
    OpenMP thread that loses its core stalls every parallel region, which is why the automatic count
    (0) does not claim busy cores (the 1-minute load average at start).
    """
    if config.threads:
        n = config.threads
    else:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        busy = int(os.getloadavg()[0] + 0.5) if hasattr(os, "getloadavg") else 0
        n = max(1, min(cores, cores - busy))
    torch.set_num_threads(max(1, n))
    return n


class PriorTrainer:
    """Joint HILP + SF training on a fixed buffer (no env interaction)."""

    def __init__(self, buffer: EpisodeBuffer, config: PriorConfig, action_centre: np.ndarray, action_half: np.ndarray,
                 device: str = "cpu", observation_layout: Mapping[str, Sequence[int]] | None = None):
        """``observation_layout`` (the body's named observation slices) resolves names in ``phi.inputs``."""
        if len(buffer) < 2:
            raise ForgeError("the buffer has fewer than 2 transitions; explore longer or add expert episodes")
        self.cfg, self.device = config, device
        self.buffer = buffer
        self.data = TorchTransitions.from_buffer(buffer, device)
        centre = torch.as_tensor(action_centre, dtype=torch.float32, device=device)
        half = torch.as_tensor(action_half, dtype=torch.float32, device=device)
        self.data.actions = ((self.data.actions - centre) / half).clamp(-1.0, 1.0)
        loc = self.data.obs.mean(0)
        scale = self.data.obs.std(0) if len(self.data) > 1 else torch.ones_like(loc)
        c = config
        d = c.feature_dim
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the caller's RNG
            torch.manual_seed(c.seed)
            phi = c.phi
            self.hilp = HILP(buffer.obs_dim, d, phi.hidden_dim, phi.lr, phi.tau, c.gamma, phi.expectile,
                             phi.mean_momentum, bound_targets=bool(phi.bound_targets), loss=phi.loss,
                             columns=input_columns(phi.inputs, buffer.obs_dim, observation_layout)).to(device)
            self.agent = SFAgent(buffer.obs_dim, buffer.act_dim, d, c.hidden_dim, c.lr, c.sf_tau, c.gamma, c.noise_std,
                                 c.noise_clip, c.actor_update_every, c.bc_alpha).to(device)
        self.hilp.set_normaliser(loc, scale)
        self.agent.set_normaliser(loc, scale)
        self.gen = torch.Generator(device=device).manual_seed(c.seed)
        self.cov = torch.eye(d, device=device)
        self.cov_pinv = torch.eye(d, device=device)
        self.steps = 0
        self.wall_s = 0.0  # training wall time over every session of a resumed training

    def state_dict(self) -> dict[str, Any]:
        """Everything the next gradient step depends on, so that a restored trainer continues exactly
        as an uninterrupted one would (optimiser moments, the sampling generator, Σ, the counters)."""
        return {
            "steps": self.steps, "wall_s": self.wall_s, "generator": self.gen.get_state(),
            "cov": self.cov, "cov_pinv": self.cov_pinv,
            "hilp": self.hilp.state_dict(), "hilp_opt": self.hilp.opt.state_dict(),
            "hilp_mean_initialised": self.hilp.mean_initialised,
            "agent": self.agent.state_dict(), "actor_opt": self.agent.actor_opt.state_dict(),
            "sf_opt": self.agent.sf_opt.state_dict(), "agent_updates": self.agent.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.hilp.load_state_dict(state["hilp"])
        self.hilp.opt.load_state_dict(state["hilp_opt"])
        self.hilp.mean_initialised = bool(state["hilp_mean_initialised"])
        self.agent.load_state_dict(state["agent"])
        self.agent.actor_opt.load_state_dict(state["actor_opt"])
        self.agent.sf_opt.load_state_dict(state["sf_opt"])
        self.agent.updates = int(state["agent_updates"])
        self.gen.set_state(state["generator"])
        self.cov = state["cov"].to(self.device)
        self.cov_pinv = state["cov_pinv"].to(self.device)
        self.steps, self.wall_s = int(state["steps"]), float(state["wall_s"])

    def refresh_cov(self, samples: int | None = None) -> None:
        """Σ = E[φ̃φ̃ᵀ] over ~cov_samples buffer states, with its pseudo-inverse cached."""
        n = min(samples or self.cfg.cov_samples, len(self.data))
        idx = self.data.sample(n, self.gen)
        f = self.hilp.features(self.data.next_obs[idx])
        self.cov = f.T @ f / n
        self.cov_pinv = torch.linalg.pinv(self.cov, hermitian=True)

    def step(self) -> dict[str, torch.Tensor]:
        c, data = self.cfg, self.data
        if self.steps % c.cov_refresh == 0:
            self.refresh_cov()
        idx = data.sample(c.batch_size, self.gen)
        goals = data.sample_goals(idx, c.phi.p_future_goal, c.phi.geom_p, self.gen)
        obs, nxt = data.obs[idx], data.next_obs[idx]
        out = self.hilp.update(obs, nxt, data.obs[goals], (goals == idx).float())
        feats = self.hilp.features(nxt)
        z = self.agent.sample_z(feats, self.cov_pinv, self.gen)
        not_done = 1.0 - data.terminated[idx] * c.sf_terminations  # exactly 1 - terminated under the default
        out.update(self.agent.update(obs, data.actions[idx], nxt, not_done, feats, z, generator=self.gen))
        self.steps += 1
        return out

    def train(self, steps: int, progress: bool = True, log_every: int = 500,
              on_log: Callable[[dict[str, Any]], None] | None = None,
              checkpoint: Callable[[], None] | None = None, checkpoint_every: int = 0) -> dict[str, Any]:
        """Train until ``self.steps == steps`` (a restored trainer goes on from its step count).

        ``checkpoint`` is called every ``checkpoint_every`` steps (0: never) and, before the
        ``KeyboardInterrupt`` is re-raised, when Ctrl-C or SIGTERM stops the training: the signal
        is acted on between two steps, so the saved state is one an uninterrupted run passes through.
        """
        bar = ProgressBar(steps, "pretrain", progress)
        start, t0 = self.steps, time.perf_counter()
        last: dict[str, float] = {}

        def elapsed() -> float:
            return time.perf_counter() - t0

        try:
            with stops_between_steps() as stop:
                while self.steps < steps:
                    out = self.step()
                    i = self.steps
                    if i % log_every == 0 or i == steps:
                        last = {k: float(v) for k, v in out.items()}
                        rate = (i - start) / max(elapsed(), 1e-9)
                        if on_log:
                            on_log({"step": i, "grad_steps_per_s": rate, **last})
                        bar.update(i, info=f"{rate:,.0f} grad steps/s  phi {last['phi_loss']:.3f}  sf {last['sf_loss']:.3f}")
                    if stop.requested or (checkpoint_every and i % checkpoint_every == 0 and i < steps):
                        if checkpoint:
                            self.wall_s, t0 = self.wall_s + elapsed(), time.perf_counter()
                            start = i
                            checkpoint()
                        if stop.requested:
                            raise stop.interrupt()
        finally:
            bar.close()
        self.wall_s += elapsed()
        self.refresh_cov(max(self.cfg.cov_samples, 1))  # final Σ from the frozen φ and μ
        wall = self.wall_s
        return {"grad_steps": self.steps, "wall_time_s": wall,
                "grad_steps_per_s": self.steps / wall if wall > 0 else 0.0, "final_losses": last}

    def to_prior(self, config: PriorConfig, manifest: dict[str, Any]) -> SkillPrior:
        phi = self.hilp.phi.member(0).eval()
        actor = _copy_module(self.agent.actor)
        sf = _copy_module(self.agent.sf)
        return SkillPrior(phi, actor, sf, self.hilp.mean.detach().clone(), self.cov.detach().clone(),
                          self.cov_pinv.detach().clone(), self.buffer, config, manifest)


def _copy_module(m: torch.nn.Module) -> Any:
    import copy

    out = copy.deepcopy(m).eval()
    for p in out.parameters():
        p.requires_grad_(False)
    return out


def _check_run(out: Path, record: dict[str, Any]) -> None:
    path = out / RUN_FILE
    if path.is_file():
        old = read_json(path)
        keys = ["embodiment", "buffer_variant", "expert", "expert_episodes", "explore_from"]
        diff = [k for k in keys if old.get(k) != record.get(k)]
        recorded = stored_settings(old.get("config", {}))
        diff += changed_settings(exploration_settings(recorded), exploration_settings(stored_settings(record["config"])))
        started = (out / EXPLORE_DIR).exists() or (out / EXPERT_DIR).exists()
        if diff and started:
            raise ForgeError(
                f"{out} holds a pretraining with different settings ({', '.join(diff)}); pass a fresh --out or the same settings"
            )
        changes = software_changes(old.get("software"), record["software"])
        earlier = list(old.get("earlier_software", [])) if started else []
        if changes and started:
            log.warning("%s holds a pretraining begun under other software (%s): its finished phases are kept, and "
                        "the manifest records both softwares", out, "; ".join(changes))
            earlier.append(old["software"])
        if earlier:  # every software that ran some of it before this one, oldest first
            record["earlier_software"] = earlier
    atomic_write_json(path, record)


def _resume_training(trainer: PriorTrainer, path: Path, config: PriorConfig) -> list[str]:
    """Restore ``trainer`` from the checkpoint at ``path`` (if any); return the metric rows logged so far."""
    if not path.is_file():
        return []
    try:
        saved = torch.load(path, map_location=trainer.device, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - a damaged file is named, with the way out
        # torch's own message (about weights_only) would suggest unpickling the file; it is FORGE's to read
        raise ForgeError(f"cannot read the training checkpoint {path}: damaged, or not one FORGE wrote "
                         f"({type(exc).__name__}); delete it to train the prior from its first gradient step "
                         "(the buffers are kept)") from None
    ours = {k: v for k, v in config.flat().items() if k not in RESUMABLE_CHANGES}
    theirs = {k: v for k, v in stored_settings(saved["config"]).items() if k not in RESUMABLE_CHANGES}
    diff = changed_settings(theirs, ours)
    if diff:
        raise ForgeError(f"{path} holds a training made with other settings ({', '.join(diff)}); pass the same settings "
                         "to continue it, or delete the file to train from the first gradient step")
    if saved["trainer"]["steps"] > config.train_steps:
        raise ForgeError(f"{path} is at gradient step {saved['trainer']['steps']:,}, past --train-steps "
                         f"{config.train_steps:,}; pass at least that many, or delete the file to train again")
    trainer.load_state_dict(saved["trainer"])
    log.info("training continues from gradient step %d (%s)", trainer.steps, path)
    return list(saved["metric_rows"])


def pretrain(
    embodiment: str,
    config: PriorConfig,
    out_dir: str | Path,
    buffer_variant: str = "rnd",
    expert: str | None = None,
    expert_episodes: int | None = None,
    progress: bool = True,
    explore_from: str | Path | None = None,
    provenance: Mapping[str, Any] | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
) -> SkillPrior:
    """Build the prior of ``embodiment`` in ``out_dir`` and return it (loaded from disk if already done).

    ``buffer_variant`` is ``rnd`` (exploration only), ``expert`` (demonstrations only) or
    ``rnd+expert``; ``expert`` names the demonstrations: a Minari dataset id, a Minari dataset
    directory, or a ``.npz`` written by :func:`forge.prior.collect_episodes`.

    ``explore_from`` reuses the RND episodes of an existing prior (or pretraining directory) instead
    of exploring again: a hybrid prior bootstrapped from an RND-only one then shares its exploration,
    and its cost is counted once. ``provenance`` is stored in the manifest; its
    ``upstream_env_steps`` (e.g. the FORGE run whose policies supplied the demonstrations) is added
    to the manifest's ``pretraining_env_steps``, the count every run's cost table starts from.

    Exploration saves a checkpoint every ``checkpoint_every`` env steps and training every
    ``checkpoint_every`` gradient steps (0: only when stopped), and both on Ctrl-C or SIGTERM, which
    end the call with :class:`~forge.errors.Interrupted`; calling again with the same arguments
    continues where it stopped, to the same prior.
    """
    from forge.tasks import get_embodiment

    if buffer_variant not in BUFFER_VARIANTS:
        raise ForgeError(f"unknown buffer variant {buffer_variant!r}; choose one of {', '.join(BUFFER_VARIANTS)}")
    if "expert" in buffer_variant and not expert:
        raise ForgeError(f"buffer variant {buffer_variant!r} needs demonstrations; pass --expert DATASET_ID_OR_FILE")
    if checkpoint_every < 0:
        raise ForgeError(f"checkpoint_every must be >= 0 (0: save the training only when stopped), got {checkpoint_every}")
    emb = get_embodiment(embodiment)
    input_columns(config.phi.inputs, emb.obs_dim, emb.observation_layout)  # a wrong column fails before exploring
    out = Path(out_dir)
    if (out / MANIFEST).is_file():
        old = read_json(out / RUN_FILE) if (out / RUN_FILE).is_file() else {}
        if stored_settings(old.get("config", {})) != stored_settings(config.to_dict()) or old.get("buffer_variant") != buffer_variant:
            log.warning("%s already holds a finished prior made with other settings; loading it unchanged "
                        "(use a fresh --out to pretrain again)", out)
        return SkillPrior.load(out, device=config.resolved_device())
    out.mkdir(parents=True, exist_ok=True)
    device = config.resolved_device()
    threads = set_threads(config)
    n_expert = int(expert_episodes if expert_episodes is not None else config.expert_episodes)
    record = {"embodiment": embodiment, "buffer_variant": buffer_variant, "expert": expert,
              "expert_episodes": n_expert if expert else None, "config": config.to_dict(),
              "explore_from": str(explore_from) if explore_from else None, "software": software()}
    _check_run(out, record)

    probe = emb.make_explore_env(0)
    centre, half = unit_action_scale(probe.action_space)
    probe.close()
    t_start = time.perf_counter()
    summary: dict[str, Any] = {"device": device, "threads": threads}
    buffer = _phase_buffers(out, embodiment, config, buffer_variant, expert, n_expert, explore_from, progress,
                            checkpoint_every, device, summary)
    trainer = PriorTrainer(buffer, config, centre, half, device, emb.observation_layout)
    checkpoint_path = out / TRAIN_CHECKPOINT
    rows = _resume_training(trainer, checkpoint_path, config)
    health = HealthMonitor(trainer.hilp.value_floor)
    for row in rows:  # a resumed training's earlier rows count too
        health.observe(json.loads(row))

    def on_log(row: dict[str, Any]) -> None:
        rows.append(json.dumps(row))
        health.observe(row)

    def save_checkpoint() -> None:
        atomic_torch_save(checkpoint_path, {"trainer": trainer.state_dict(), "config": config.to_dict(),
                                            "metric_rows": list(rows)})

    try:
        summary["train"] = trainer.train(config.train_steps, progress=progress, on_log=on_log,
                                         checkpoint=save_checkpoint, checkpoint_every=checkpoint_every)
    except KeyboardInterrupt as stop:
        raise Interrupted(
            f"stopped by {stopped_by(stop)} at gradient step {trainer.steps:,} of {config.train_steps:,}; the buffers "
            f"and the training so far are kept in {out}: run the same forge pretrain command to continue") from None
    atomic_write_text(out / METRICS_FILE, "\n".join(rows) + ("\n" if rows else ""))
    manifest = _manifest(emb, embodiment, buffer, buffer_variant, expert, explore_from, provenance, summary,
                         centre, half, health, time.perf_counter() - t_start, record["software"],
                         record.get("earlier_software", []))
    prior = trainer.to_prior(config, manifest)
    prior.save(out)
    checkpoint_path.unlink(missing_ok=True)  # the prior is complete (manifest written last)
    return prior


def _phase_buffers(out: Path, embodiment: str, config: PriorConfig, buffer_variant: str, expert: str | None,
                   n_expert: int, explore_from: str | Path | None, progress: bool, checkpoint_every: int,
                   device: str, summary: dict[str, Any]) -> EpisodeBuffer:
    """The training buffer: the finished phases read back from ``out``, the others run (or, with
    ``explore_from``, the exploration taken from another prior) and saved as they finish."""
    parts: list[EpisodeBuffer] = []
    if "rnd" in buffer_variant:
        phase = out / EXPLORE_DIR
        if (phase / "buffer.json").is_file():
            rnd_buf = EpisodeBuffer.load(phase)
        else:
            if explore_from:
                rnd_buf = exploration_of(explore_from, embodiment)
            else:
                partial = phase / EXPLORE_PARTIAL
                try:
                    rnd_buf, _ = explore(embodiment, config, progress=progress, device=device,
                                         checkpoint_dir=partial, checkpoint_every=checkpoint_every)
                except KeyboardInterrupt as stop:
                    raise Interrupted(
                        f"stopped by {stopped_by(stop)} during exploration; the episodes so far are kept in {partial}: "
                        "run the same forge pretrain command to continue") from None
            rnd_buf.save(phase)
            shutil.rmtree(phase / EXPLORE_PARTIAL, ignore_errors=True)  # the buffer is complete (buffer.json last)
        summary["explore"] = rnd_buf.meta.get("explore", {})
        parts.append(rnd_buf)
    if "expert" in buffer_variant:
        from forge.prior.expert import load_expert

        phase = out / EXPERT_DIR
        if (phase / "buffer.json").is_file():
            exp_buf = EpisodeBuffer.load(phase)
        else:
            exp_buf = load_expert(expert, embodiment, n_expert, seed=config.seed)  # type: ignore[arg-type]
            exp_buf.save(phase)
        summary["expert"] = exp_buf.meta.get("expert", {})
        parts.append(exp_buf)
    return parts[0] if len(parts) == 1 else _concat(parts)


def _manifest(emb: Any, embodiment: str, buffer: EpisodeBuffer, buffer_variant: str, expert: str | None,
              explore_from: str | Path | None, provenance: Mapping[str, Any] | None, summary: dict[str, Any],
              centre: np.ndarray, half: np.ndarray, health: HealthMonitor, wall_s: float,
              made_with: dict[str, Any], earlier_software: list[dict[str, Any]]) -> dict[str, Any]:
    from forge.tasks import embodiment_tasks

    manifest = {
        "embodiment": embodiment,
        "tasks": [t.name for t in embodiment_tasks(embodiment)],
        "observation_layout": {k: list(v) for k, v in emb.observation_layout.items()},
        "action_centre": centre.tolist(),
        "action_half_range": half.tolist(),
        "buffer_variant": buffer_variant,
        "expert": expert,
        "env_steps": int(summary.get("explore", {}).get("env_steps", 0)),
        "expert_transitions": int(sum(e.length for e in buffer.episodes() if e.source != "rnd")),
        "explore_from": str(explore_from) if explore_from else None,
        "provenance": dict(provenance or {}),
        "training": summary,
        "health": health.summary(),
        "total_wall_time_s": wall_s,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "software": made_with,  # this session's, read once when it began (pretrain.json holds the same)
        # the software of earlier sessions of a resumed pretraining, where it differed (oldest first)
        "earlier_software": list(earlier_software),
    }
    manifest["pretraining_env_steps"] = (manifest["env_steps"] + manifest["expert_transitions"]
                                         + int((provenance or {}).get("upstream_env_steps", 0)))
    return manifest


def exploration_of(source: str | Path, embodiment: str) -> EpisodeBuffer:
    """The RND episodes of an existing prior directory (or of a pretraining's ``explore/`` phase)."""
    src = Path(source)
    if (src / EXPLORE_DIR / "buffer.json").is_file():
        buf = EpisodeBuffer.load(src / EXPLORE_DIR, mmap=False)
        manifest = read_json(src / MANIFEST) if (src / MANIFEST).is_file() else {}
    elif (src / MANIFEST).is_file():
        manifest = read_json(src / MANIFEST)
        buf = EpisodeBuffer.load(src / "buffer", mmap=False)
    else:
        raise ForgeError(f"{src} is neither a prior directory nor a pretraining directory; pass one to --explore-from")
    if manifest.get("embodiment", embodiment) != embodiment:
        raise ForgeError(f"{src} is a prior of embodiment {manifest['embodiment']!r}, not {embodiment!r}")
    rnd = [i for i, e in enumerate(buf.episodes()) if e.source == "rnd"]
    if not rnd:
        raise ForgeError(f"{src} holds no RND exploration episodes to reuse")
    out = buf.select_episodes(rnd)
    explored = buf.meta.get("explore") or manifest.get("training", {}).get("explore") or {}
    out.meta = {"explore": dict(explored, env_steps=int(explored.get("env_steps", len(out))), reused_from=str(src))}
    return out


def _concat(parts: list[EpisodeBuffer]) -> EpisodeBuffer:
    shapes: dict[str, tuple[int, ...]] = {}
    for p in parts:
        shapes.update(p.field_shapes)
    out = EpisodeBuffer(parts[0].obs_dim, parts[0].act_dim, shapes, capacity=sum(len(p) for p in parts))
    for p in parts:
        out.extend(p)
    out.meta = {k: v for p in parts for k, v in p.meta.items()}
    return out
