"""The exploration loop: RND-driven TD3 fills the prior's buffer, episode by episode, resumable.

:func:`explore` runs ``explore.steps`` env steps (uniform random actions for the first
``explore.seed_steps``), stores every episode with every reward input, and saves itself at episode ends
(``explore/partial/``: appended episode chunks, then the learners' and generators' state), so a
stopped or killed exploration continues to the buffer an uninterrupted one would have made.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from forge.errors import ForgeError
from forge.io import atomic_save_npy, atomic_torch_save
from forge.prior.action_noise import EpisodeNoise, episode_length
from forge.prior.buffer import EpisodeBuffer
from forge.prior.config import PriorConfig, changed_settings, exploration_settings, stored_settings
from forge.prior.explore_envs import ExploreEnvs, env_kind
from forge.prior.physics import PhysicsState, physics_state_of
from forge.prior.progress import ProgressBar
from forge.prior.recording import FieldReader, stack_rows, unit_action_scale
from forge.prior.rnd import RND
from forge.prior.td3_explorer import TD3Explorer
from forge.stopping import stops_between_steps


EXPLORE_STATE = "state.pt"
"""In an exploration checkpoint directory: the learners, generators and counters; written after the
episode chunks (``chunk-NNNNN/``) it counts, so a chunk it does not count is ignored."""

PHYSICS_FILE = "physics_states.npy"
"""In a chunk, with restarts on: the simulator state after each of its steps (where a restart may begin)."""


def _familiar(novelty: list[float], steps: int, frac: float, recent_reward: list[float]) -> bool:
    """Whether the episode's last ``steps`` states were all familiar: their mean novelty is below ``frac``
    of the mean novelty of the recent training batches (states drawn from the whole buffer)."""
    if len(novelty) < steps:
        return False
    return float(np.mean(novelty[-steps:])) < frac * float(np.mean(recent_reward))


def explore(
    embodiment: str,
    config: PriorConfig,
    progress: bool = True,
    device: str | None = None,
    on_episode: Callable[[int, int], None] | None = None,
    checkpoint_dir: str | Path | None = None,
    checkpoint_every: int = 0,
) -> tuple[EpisodeBuffer, dict[str, Any]]:
    """Collect ``config.explore.steps`` env steps with RND-driven TD3; return the buffer and a summary.

    The first ``config.explore.seed_steps`` actions are uniform random. Episodes run to termination or
    truncation; the last episode is cut at ``explore.steps`` (marked truncated) so the budget is exact.
    Two settings, both off by default, change where episodes begin and end (docs/prior.md): with
    ``explore.restart_prob`` an episode may start from the most novel of a few stored simulator states
    instead of a reset (a body that falls within a few dozen steps then explores on from where it got
    to, not from standing again), and with ``explore.novelty_cut_steps`` an episode whose last N
    states were all familiar is cut (a body lying or stuck on its back stops filling the buffer).

    With ``checkpoint_dir`` the exploration is saved there at the first episode end after every
    ``checkpoint_every`` env steps (0: never) and when Ctrl-C or SIGTERM stops it (at the end of the
    running episode; a second signal stops at once), and a later call continues from the directory
    exactly as if it had never stopped. The caller deletes the directory once the buffer is kept.
    """
    from forge.tasks import embodiment_tasks, get_embodiment

    emb = get_embodiment(embodiment)
    reader = FieldReader(embodiment_tasks(embodiment))
    device = device or config.resolved_device()
    with torch.random.fork_rng(devices=[] if device == "cpu" else None):
        torch.manual_seed(config.seed)
        run = _Exploration(emb, reader, config, device)
        directory = Path(checkpoint_dir) if checkpoint_dir is not None else None
        if directory is not None:
            run.restore(directory)
        run.run(progress, on_episode, directory, checkpoint_every)
    return run.buf, run.summary()


class _Exploration:
    """What RND exploration carries from one episode to the next: the buffer so far (and its torch
    copy for sampling), both learners with their optimisers, both random generators and the counters.
    Env instances carry nothing, since every episode resets with its own seed; so an exploration saved
    after any episode continues from disk as if it had never stopped."""

    def __init__(self, emb: Any, reader: FieldReader, config: PriorConfig, device: str):
        self.emb, self.reader, self.cfg, self.device = emb, reader, config, device
        self.total = total = int(config.explore.steps)
        cap = max(total, 1)
        self.buf = EpisodeBuffer(emb.obs_dim, emb.act_dim, reader.shapes, capacity=cap)
        self.obs_t = torch.zeros(cap, emb.obs_dim, device=device)
        self.act_t = torch.zeros(cap, emb.act_dim, device=device)  # in [-1, 1], as the agent acts
        self.nxt_t = torch.zeros(cap, emb.obs_dim, device=device)
        self.nd_t = torch.ones(cap, device=device)
        self.rnd = RND(emb.obs_dim, config.rnd.hidden, config.rnd.out, config.rnd.obs_clip, config.rnd.lr).to(device)
        self.agent = TD3Explorer(emb.obs_dim, emb.act_dim, config).to(device)
        self.rng = np.random.default_rng(config.seed)
        self.step = self.episode = 0
        self.recent_reward: list[float] = []
        self.wall_s = 0.0
        self.chunks = self.episodes_saved = 0
        self.restarts = self.novelty_cuts = 0
        self.episode_kinds: list[str] = []  # per episode, which exploration env made it (see env_kind)
        self.start_ages: list[int] = []  # per episode, steps since a reset at its first state (0 unless restarted)
        self.physics: PhysicsState | None = None
        self.snapshots: np.ndarray | None = None  # (cap, qpos + qvel) after each step, kept only for restarts

    # ------------------------------------------------------------------ the loop

    def _make_env(self) -> Callable[[int], Any]:
        """The embodiment's exploration envs; under ``explore.task_termination`` those that end an
        episode where the body's tasks do, where the embodiment has such a variant."""
        ending = self.emb.make_task_terminating_explore_env
        return ending if self.cfg.explore.task_termination and ending is not None else self.emb.make_explore_env

    def run(self, progress: bool, on_episode: Callable[[int, int], None] | None, directory: Path | None,
            checkpoint_every: int) -> None:
        bar = ProgressBar(self.total, "explore", progress)
        envs = ExploreEnvs(self._make_env())
        if self.cfg.explore.restart_prob > 0:
            probe = envs.get(self.episode)
            self._enable_restarts(probe)
            envs.release(probe)
        t0, saved_at = time.perf_counter(), self.step

        def save() -> None:
            nonlocal t0, saved_at
            now = time.perf_counter()
            self.wall_s, t0, saved_at = self.wall_s + now - t0, now, self.step
            self.save(directory)  # type: ignore[arg-type]

        try:
            with stops_between_steps() as stop:
                while self.step < self.total:
                    env = envs.get(self.episode)
                    self._episode(env, bar)
                    envs.release(env)
                    if on_episode:
                        on_episode(self.episode, self.step)
                    due = checkpoint_every and self.step // checkpoint_every > saved_at // checkpoint_every
                    if directory is not None and (stop.requested or (due and self.step < self.total)):
                        save()
                    if stop.requested:
                        raise stop.interrupt()
        finally:
            bar.close()
            envs.close()
        self.wall_s += time.perf_counter() - t0

    def _episode(self, env: Any, bar: ProgressBar) -> None:
        """One episode, appended to the buffer; the learners update as it runs."""
        config, emb, device, rng, total = self.cfg, self.emb, self.device, self.rng, self.total
        obs_t, act_t, nxt_t, nd_t, rnd, agent = self.obs_t, self.act_t, self.nxt_t, self.nd_t, self.rnd, self.agent
        cap = config.explore.episode_steps or None
        stuck = emb.explore_stuck if config.explore.truncate_stuck else None
        step, recent_reward = self.step, self.recent_reward
        centre, half = unit_action_scale(env.action_space)
        obs, _ = env.reset(seed=config.seed + self.episode)
        kind, start_age = env_kind(env), 0
        if config.explore.restart_prob > 0 and step >= config.explore.seed_steps and rng.random() < config.explore.restart_prob:
            obs, start_age = self._restart(env, obs, step, kind)
        cut_steps, novelty = config.explore.novelty_cut_steps, []
        noise = EpisodeNoise(config.explore.noise_beta, emb.act_dim, rng, cap or episode_length(env))
        rows: list[dict[str, np.ndarray]] = []
        o_list, a_list, n_list, term, trunc = [], [], [], [], []
        done, t = False, 0
        while not done and step < total:
            if step < config.explore.seed_steps:
                unit = noise.random_action()
            else:
                with torch.no_grad():
                    o = torch.as_tensor(obs, dtype=torch.float32, device=device).unsqueeze(0)
                    unit = noise.perturb(agent.actor(o)[0].cpu().numpy(), config.explore.noise_std)
            action = (centre + half * unit).astype(np.float32)
            nxt, reward, terminated, truncated, info = env.step(action)
            info = dict(info, env_reward=float(reward))
            rows.append(self.reader(env, nxt, action, info))
            o_list.append(obs), a_list.append(action), n_list.append(nxt)
            term.append(bool(terminated)), trunc.append(bool(truncated))
            obs_t[step] = torch.as_tensor(obs, dtype=torch.float32)
            act_t[step] = torch.as_tensor(unit)
            nxt_t[step] = torch.as_tensor(nxt, dtype=torch.float32)
            nd_t[step] = 0.0 if terminated else 1.0
            rnd.obs_rms.update(nxt_t[step : step + 1])
            if self.snapshots is not None:
                self.snapshots[step] = self.physics.snapshot(env)  # type: ignore[union-attr]
            if cut_steps and recent_reward:
                novelty.append(float(rnd.reward(nxt_t[step : step + 1])[0]))
            step, t = step + 1, t + 1
            if not terminated and ((cap is not None and t >= cap) or (stuck is not None and stuck(nxt))):
                truncated = trunc[-1] = True
            elif not terminated and cut_steps and _familiar(novelty, cut_steps, config.explore.novelty_cut_frac,
                                                             recent_reward):
                truncated = trunc[-1] = True
                self.novelty_cuts += 1
            obs, done = nxt, bool(terminated or truncated)

            if step == config.explore.seed_steps and step < total:
                loc, scale = obs_t[:step].mean(0), obs_t[:step].std(0)
                agent.set_normaliser(loc, scale)
            if step >= min(config.explore.seed_steps, total) and step >= config.explore.batch_size and step % config.explore.update_every == 0:
                idx = torch.randint(0, step, (config.explore.batch_size,), device=device)
                r = rnd.update(nxt_t[idx])
                recent_reward.append(float(r.mean()))
                bonus = config.explore.alive_bonus
                for k in range(config.explore.updates_per_step):
                    if k:  # the novelty model learns once per update step; extra explorer steps read it unchanged
                        idx = torch.randint(0, step, (config.explore.batch_size,), device=device)
                        r = rnd.reward(nxt_t[idx])
                    if step > config.explore.seed_steps:
                        agent.update(obs_t[idx], act_t[idx], r + bonus * nd_t[idx] if bonus else r, nxt_t[idx],
                                     nd_t[idx])
                recent_reward = recent_reward[-50:]
            if step % 250 == 0 or step == total:
                bar.update(step, self.episode + 1, float(np.mean(recent_reward)) if recent_reward else float("nan"))
        if step == total and not done:
            trunc[-1] = True
        self.buf.add_episode(np.stack(o_list), np.stack(a_list), np.stack(n_list), np.asarray(term), np.asarray(trunc),
                             stack_rows(rows, self.reader.shapes), "rnd")
        self.step, self.recent_reward = step, recent_reward
        self.episode_kinds.append(kind)
        self.start_ages.append(start_age)
        self.episode += 1

    # ------------------------------------------------------------------ restarts

    def _enable_restarts(self, env: Any) -> None:
        physics = physics_state_of(env)
        if physics is None:
            raise ForgeError(f"explore.restart_prob={self.cfg.explore.restart_prob} starts episodes from stored simulator "
                             f"states, but the {self.emb.name} exploration env ({type(env.unwrapped).__name__}) is not a "
                             "MuJoCo env whose state can be set (env.unwrapped.set_state); use explore.restart_prob=0")
        self.physics = physics
        if self.snapshots is None:
            self.snapshots = np.zeros((max(self.total, 1), physics.size), dtype=np.float64)

    def _restart(self, env: Any, obs: np.ndarray, step: int, kind: str) -> tuple[np.ndarray, int]:
        """Put ``env`` in one of ``explore.restart_pool`` stored states (drawn uniformly among the steps so
        far, less those within ``explore.restart_margin`` steps of the fall that ended their own episode:
        a body already falling would only fall again, and less those another kind of exploration env
        made: the humanoid's supine states would end an upright episode at its first step) and return its
        observation and age; ``obs`` and 0, the reset's, when no stored state qualifies.

        ``explore.restart_pick`` says which of the pool: ``"novel"``, the one RND finds least familiar;
        ``"oldest"``, the one the body reached after the most steps since a reset, counting the steps of
        the episodes it was restarted from (so each restart extends the longest run of not falling the
        buffer holds, in the spirit of Go-Explore's return-then-explore)."""
        if step == 0:  # nothing stored yet (explore.seed_steps=0)
            return obs, 0
        pool = self.rng.integers(0, step, int(self.cfg.explore.restart_pool))
        starts = np.asarray(self.buf.episode_starts)
        if len(set(self.episode_kinds)) > 1:
            kinds = np.asarray(self.episode_kinds)
            pool = pool[np.repeat((kinds == kind) | (kinds == ""), np.diff([*starts, step]))[pool]]  # "": before kinds
        last = np.append(starts[1:], step) - 1  # each stored episode's last step
        fell = self.nd_t[torch.as_tensor(last, device=self.device)].cpu().numpy() == 0  # it ended in a termination
        episode = np.searchsorted(starts, pool, side="right") - 1
        keep = ~fell[episode] | (last[episode] - pool >= self.cfg.explore.restart_margin)
        pool, episode = pool[keep], episode[keep]
        if len(pool) == 0:
            return obs, 0
        ages = np.asarray(self.start_ages, dtype=np.int64)[episode] + (pool - starts[episode]) + 1
        if self.cfg.explore.restart_pick == "oldest":
            best = int(np.argmax(ages))
        else:
            best = int(np.argmax(self.rnd.reward(self.nxt_t[torch.as_tensor(pool, device=self.device)]).cpu().numpy()))
        chosen = int(pool[best])
        self.physics.restore(env, self.snapshots[chosen])  # type: ignore[union-attr,index]
        self.restarts += 1
        return self.nxt_t[chosen].cpu().numpy(), int(ages[best])

    def summary(self) -> dict[str, Any]:
        wall = self.wall_s
        out = {
            "env_steps": self.step,
            "episodes": self.episode,
            "wall_time_s": wall,
            "env_steps_per_s": self.step / wall if wall > 0 else 0.0,
            "final_mean_intrinsic_reward": float(np.mean(self.recent_reward)) if self.recent_reward else None,
            "agent_updates": self.agent.updates,
        }
        if self.cfg.explore.restart_prob > 0:
            out["restarts"] = self.restarts
            lengths = np.diff([*self.buf.episode_starts, self.step])
            out["longest_run"] = int(max(np.asarray(self.start_ages) + lengths, default=0))  # steps since a reset
        if self.cfg.explore.novelty_cut_steps:
            out["novelty_cuts"] = self.novelty_cuts
        self.buf.meta["explore"] = out
        return out

    # ------------------------------------------------------------------ checkpoint

    def settings(self) -> dict[str, Any]:
        """The settings exploration reads (a checkpoint continues only under the same ones)."""
        return exploration_settings(self.cfg.flat())

    def save(self, directory: Path) -> None:
        """Append the episodes finished since the last save as one chunk, then write the state, last."""
        if self.episode > self.episodes_saved:
            chunk = directory / f"chunk-{self.chunks:05d}"
            shutil.rmtree(chunk, ignore_errors=True)  # what a save cut short left (the state never counted it)
            start = self.buf.episodes()[self.episodes_saved].start
            atomic_save_npy(chunk / "unit_actions.npy", self.act_t[start : self.step].cpu().numpy())
            if self.snapshots is not None:
                atomic_save_npy(chunk / PHYSICS_FILE, self.snapshots[start : self.step])
            self.buf.select_episodes(range(self.episodes_saved, self.episode)).save(chunk)
            self.chunks, self.episodes_saved = self.chunks + 1, self.episode
        state = {
            "config": self.settings(),
            "step": self.step, "episode": self.episode, "chunks": self.chunks, "wall_s": self.wall_s,
            "recent_reward": list(self.recent_reward), "restarts": self.restarts, "novelty_cuts": self.novelty_cuts,
            "episode_kinds": list(self.episode_kinds), "start_ages": list(self.start_ages),
            "numpy_rng": json.dumps(self.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state(self.device) if self.device.startswith("cuda") else None,
            "rnd": self.rnd.state_dict(), "rnd_opt": self.rnd.opt.state_dict(),
            "agent": self.agent.state_dict(), "agent_updates": self.agent.updates,
            "actor_opt": self.agent.actor_opt.state_dict(), "critic_opt": self.agent.critic_opt.state_dict(),
        }
        atomic_torch_save(directory / EXPLORE_STATE, state)

    def restore(self, directory: Path) -> None:
        """Continue from ``directory`` if it holds a saved exploration (else start from step 0)."""
        path = directory / EXPLORE_STATE
        if not path.is_file():
            return
        try:
            saved = torch.load(path, map_location=self.device, weights_only=True)
            for k in range(int(saved["chunks"])):
                chunk = directory / f"chunk-{k:05d}"
                part = EpisodeBuffer.load(chunk, mmap=False)
                units = np.load(chunk / "unit_actions.npy")
                a, b = len(self.buf), len(self.buf) + len(part)
                self.buf.extend(part)
                self.obs_t[a:b] = torch.as_tensor(part.observations, device=self.device)
                self.act_t[a:b] = torch.as_tensor(units, device=self.device)
                self.nxt_t[a:b] = torch.as_tensor(part.next_observations, device=self.device)
                self.nd_t[a:b] = torch.as_tensor(1.0 - part.terminated.astype(np.float32), device=self.device)
                if self.cfg.explore.restart_prob > 0:
                    if self.snapshots is None:
                        self.snapshots = np.zeros((max(self.total, 1), np.load(chunk / PHYSICS_FILE).shape[1]))
                    self.snapshots[a:b] = np.load(chunk / PHYSICS_FILE)
        except Exception as exc:  # noqa: BLE001 - a damaged checkpoint is named, with the way out
            raise ForgeError(f"cannot read the exploration checkpoint in {directory}: damaged, or not one FORGE wrote "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); delete the "
                             "directory to explore from the first step") from None
        theirs, ours = exploration_settings(stored_settings(saved["config"])), self.settings()
        diff = changed_settings(theirs, ours)
        if diff:
            raise ForgeError(f"{directory} holds an exploration made with other settings ({', '.join(diff)}); pass the "
                             "same settings to continue it, or delete the directory to explore from the first step")
        if len(self.buf) != saved["step"] or self.buf.num_episodes != saved["episode"]:
            raise ForgeError(f"the exploration checkpoint in {directory} holds {len(self.buf)} steps in "
                             f"{self.buf.num_episodes} episodes, its state says {saved['step']} in {saved['episode']}; "
                             "delete the directory to explore from the first step")
        self.rnd.load_state_dict(saved["rnd"])
        self.rnd.opt.load_state_dict(saved["rnd_opt"])
        self.agent.load_state_dict(saved["agent"])
        self.agent.actor_opt.load_state_dict(saved["actor_opt"])
        self.agent.critic_opt.load_state_dict(saved["critic_opt"])
        self.agent.updates = int(saved["agent_updates"])
        self.rng.bit_generator.state = json.loads(saved["numpy_rng"])
        torch.set_rng_state(saved["torch_rng"])
        if saved["cuda_rng"] is not None and self.device.startswith("cuda"):
            torch.cuda.set_rng_state(saved["cuda_rng"], self.device)
        self.step, self.episode, self.wall_s = int(saved["step"]), int(saved["episode"]), float(saved["wall_s"])
        self.chunks, self.episodes_saved = int(saved["chunks"]), self.episode
        self.recent_reward = [float(x) for x in saved["recent_reward"]]
        self.restarts, self.novelty_cuts = int(saved.get("restarts", 0)), int(saved.get("novelty_cuts", 0))
        # a checkpoint from before kinds were recorded: its episodes may be restored into any env, as then
        self.episode_kinds = [str(k) for k in saved.get("episode_kinds", [""] * self.episode)]
        # a checkpoint from before ages were recorded: its restarted episodes count from their first state
        self.start_ages = [int(a) for a in saved.get("start_ages", [0] * self.episode)]
