"""Inherited fine-tuning of the skill-conditioned actor and successor features under one reward.

The loop (docs/adapt.md): relabel a subset of the prior buffer with the candidate reward, infer z* in
closed form, then interact online with mu(s, z_hat) + noise. Each update trains psi by TD on the frozen
features phi~(s') (twin ensemble, the target twin chosen by the smaller value), a scalar residual
critic on r - phi~(s')^T z* (the part of the reward the features cannot express), and, every
``actor_delay`` steps, the actor by deterministic policy gradient on min_k [psi_k^T z* + Q_res,k].
z* is re-fitted every ``refit_every`` steps on offline + online rows, reusing the cached Gram matrix.

Speed matters here (benchmarks/RESULTS.md): the online buffer is preallocated torch storage written in place,
features of new observations are computed once at insertion, the twin critics are one batched
ensemble call, and losses are accumulated as tensors and read only when metrics are logged.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch

from forge.adapt.checkpoint import Checkpoint
from forge.adapt.config import AdaptConfig
from forge.adapt.keep_best import KeepBest, ProbingKeepBest
from forge.adapt.nstep import n_step_rows
from forge.adapt.probes import PoseProbe, SnapshotActor
from forge.adapt.relabel import relabel_prior
from forge.adapt.reward_env import CandidateReward
from forge.adapt.sf_checkpoint import SF_KIND, ActionScale, load_sf_weights, network_shapes
from forge.adapt.skill import SkillFit, fit_skill, refit_skill, task_state_fit
from forge.prior.action_noise import EpisodeNoise, episode_length
from forge.prior.networks import (
    actor_only_step, make_adam, polyak_params, sf_td_targets, smoothed_target_action,
)
from forge.tasks import TaskSpec
from forge.tasks.holding import holds_pose
from forge.tasks.rollout import stack_steps

if TYPE_CHECKING:  # signatures only: the prior package imports torch and gymnasium
    from forge.prior.artifact import SkillPrior

@dataclass
class FineTuneResult:
    actor: torch.nn.Module
    sf: torch.nn.Module
    fit: SkillFit
    metrics: dict[str, Any] = field(default_factory=dict)


class UpdateStats:
    """The losses of one logging window's updates, summed on the device (reading a device number every
    step would wait for it) and read once per window by :meth:`window`, which returns their means."""

    def __init__(self, device: str):
        self._sums = torch.zeros(5, device=device)  # psi, residual, q TD error, actor; actor updates
        self.updates = 0

    def add_critic(self, psi_loss: torch.Tensor, residual_loss: torch.Tensor | None, q_td_error: torch.Tensor) -> None:
        self._sums[0] += psi_loss
        if residual_loss is not None:
            self._sums[1] += residual_loss
        self._sums[2] += q_td_error
        self.updates += 1

    def add_actor(self, actor_loss: torch.Tensor) -> None:
        self._sums[3] += actor_loss
        self._sums[4] += 1

    def window(self) -> dict[str, float]:
        """The window's mean losses (psi, residual, Q TD error per update; actor per actor update); resets."""
        psi, residual, q_td, actor, actor_updates = self._sums.tolist()
        n = max(self.updates, 1)
        out = {"psi_loss": psi / n, "residual_loss": residual / n, "actor_loss": actor / max(actor_updates, 1),
               "q_td_error": q_td / n}
        self._sums.zero_()
        self.updates = 0
        return out

class OnlineBuffer:
    """Preallocated ring buffer written in place, one row per env step.

    One counter, ``added`` (every row ever written), gives the rest: the write position, the rows
    held, and ``wrapped``, whether an old row was overwritten (``size == capacity`` alone cannot tell:
    a ring filled exactly to its capacity has lost nothing)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, feat_dim: int, device: str):
        z = lambda *s: torch.zeros(*s, dtype=torch.float32, device=device)  # noqa: E731
        self.obs, self.next_obs = z(capacity, obs_dim), z(capacity, obs_dim)
        self.action, self.phi_next = z(capacity, act_dim), z(capacity, feat_dim)
        self.reward, self.not_done, self.ends = z(capacity), z(capacity), z(capacity)
        self.capacity, self.added = capacity, 0

    def add(self, obs, action, next_obs, phi_next, reward: float, terminated: bool, truncated: bool = False) -> int:
        """Write one row; ``ends`` records that the episode ended here (terminated or cut), which n-step
        returns stop at (``not_done`` is 0 only where it terminated: a cut episode still bootstraps)."""
        i = self.pos
        self.obs[i].copy_(obs)
        self.action[i].copy_(action)
        self.next_obs[i].copy_(next_obs)
        self.phi_next[i].copy_(phi_next)
        self.reward[i] = reward
        self.not_done[i] = 0.0 if terminated else 1.0
        self.ends[i] = 1.0 if terminated or truncated else 0.0
        self.added += 1
        return i

    @property
    def pos(self) -> int:
        """Where the next row goes."""
        return self.added % self.capacity

    @property
    def size(self) -> int:
        """How many rows hold data."""
        return min(self.added, self.capacity)

    @property
    def wrapped(self) -> bool:
        return self.added > self.capacity


class SFFineTuner:
    """Fine-tunes an (inherited) actor and successor-feature ensemble under one candidate reward."""

    def __init__(
        self,
        prior: "SkillPrior",
        task: TaskSpec,
        reward: CandidateReward,
        config: AdaptConfig,
        *,
        init: Checkpoint | None = None,
        seed: int = 0,
        device: str = "cpu",
    ):
        prior = prior.to(device)  # phi must run where the batches live (a worker may get a CPU-loaded prior)
        resolved = config.for_task(task)  # on a body that falls the cpu preset adds its probing keeper
        self.keeper_from_preset = resolved is not config
        config = resolved
        self.prior, self.task, self.reward, self.cfg, self.seed, self.device = prior, task, reward, config, seed, device
        torch.manual_seed(seed)
        env = task.make_env()
        self.scale = ActionScale(env.action_space)
        env.close()
        self.offline = relabel_prior(prior, reward, config.relabel_size, seed, device, self.scale, task.task_states,
                                     only_task_states=config.relabel_task_states)
        self.fit = fit_skill(self.offline.phi_next, self.offline.reward, config.ridge, intercept=config.skill_intercept)
        self.initial_fit = self.fit.to_dict()
        if self.offline.in_task is not None:  # the fit seen from the task's own states (docs/adapt.md)
            self.initial_fit.update(task_state_fit(self.fit, self.offline.phi_next, self.offline.reward,
                                                   self.offline.in_task, config.ridge))
        self.d = int(self.offline.phi_next.shape[1])
        self.start = "parent" if init is not None else starting_point(config, self.fit.r2)
        self.actor = copy.deepcopy(prior.actor).to(device)
        self.sf = copy.deepcopy(prior.sf).to(device)
        if init is not None:
            load_sf_weights(self.actor, self.sf, init)
        elif self.start == "fresh":
            self.actor, self.sf = fresh_networks(self.actor, self.sf)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.sf_target = copy.deepcopy(self.sf).requires_grad_(False)
        # the actor the child started from, which ``actor_anchor`` pulls the actor back towards
        self.actor_start = copy.deepcopy(self.actor).requires_grad_(False) if config.actor_anchor > 0 else None
        self.actor_opt = make_adam(self.actor.parameters(), config.lr)
        self.sf_opt = make_adam(self.sf.parameters(), config.lr)
        # parameter lists are built once: walking module trees every step is measurable overhead
        self._actor_params = list(self.actor.parameters())
        self._polyak_actor = (list(self.actor_target.parameters()), self._actor_params)
        self._polyak_sf = (list(self.sf_target.parameters()), list(self.sf.parameters()))
        self.n_off = int(round(config.batch_size * config.offline_fraction)) if len(self.offline) else 0
        self.n_on = config.batch_size - self.n_off
        self.updates = 0
        self._loss_scale = torch.ones(2, device=device)
        self.keeper: KeepBest | ProbingKeepBest | None = None  # made by train() when ``keep_best_window`` is set
        # coloured exploration noise (adapt.noise_beta): its own generator, a sequence per training episode
        self._noise_rng = np.random.default_rng(seed) if config.noise_beta > 0 else None
        self._episode_noise: EpisodeNoise | None = None

    # ------------------------------------------------------------------ acting

    def act(self, obs: torch.Tensor, noise: bool) -> torch.Tensor:
        with torch.no_grad():
            a = self.actor(obs[None], self.fit.z_hat[None])[0]
            if noise and self._episode_noise is not None:
                coloured = torch.as_tensor(self._episode_noise.sample(), dtype=a.dtype, device=a.device)
                a = (a + self.cfg.noise_std * coloured).clamp_(-1.0, 1.0)
            elif noise:
                a = (a + self.cfg.noise_std * torch.randn_like(a)).clamp_(-1.0, 1.0)
        return a

    def policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """The deterministic policy in env action units (what evaluation runs)."""
        from forge.adapt.policy import skill_policy

        return skill_policy(self.actor, self.fit.z_hat, self.task, self.device)

    def returned_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """The deterministic policy :meth:`train` would hand back if its budget ended now: the kept copy
        of ``keep_best_window`` when there is one, else :meth:`policy` (learning curves score this)."""
        from forge.adapt.policy import skill_policy

        kept = None if self.keeper is None else self.keeper.choice()
        if kept is None:
            return self.policy()
        actor_state, _, fit = kept.state
        actor = copy.deepcopy(self.actor)
        actor.load_state_dict(actor_state)
        return skill_policy(actor, fit.z_hat, self.task, self.device)

    # ------------------------------------------------------------------ learning

    def _batch(self, online: OnlineBuffer) -> list[torch.Tensor]:
        """A minibatch of online and relabeled rows: obs, action, the state to bootstrap from, the
        (summed) features and reward, and the bootstrap's discount (gamma^m, 0 after a termination)."""
        gamma, n = self.cfg.gamma, self.cfg.n_step
        idx_on = torch.randint(0, online.size, (self.n_on,), device=self.device)
        if n == 1:
            on = one_step_rows(online, idx_on, gamma)
        else:
            summed = n_step_rows(online, idx_on, n, gamma)
            on = [online.obs.index_select(0, idx_on), online.action.index_select(0, idx_on), summed.next_obs,
                  summed.phi_next, summed.reward, summed.discount]
        if not self.n_off:
            return on
        idx_off = torch.randint(0, len(self.offline), (self.n_off,), device=self.device)
        return [torch.cat([a, b]) for a, b in zip(on, one_step_rows(self.offline, idx_off, gamma))]

    def update(self, online: OnlineBuffer, stats: UpdateStats) -> None:
        cfg = self.cfg
        obs, action, next_obs, phi_next, reward, discount = self._batch(online)
        z, z_hat = self.fit.z, self.fit.z_hat  # one skill for the whole batch: folded into the first layers
        with torch.no_grad():
            next_action = smoothed_target_action(self.actor_target, next_obs, z_hat, cfg.noise_std, cfg.noise_clip)
            # psi's targets and, against the true reward r, the residual's and the value's the actor follows;
            # each row brings its own discount (gamma^m after m summed steps), so the gamma passed is 1
            targets = sf_td_targets(self.sf_target(next_obs, next_action, z_hat), phi_next, discount, 1.0, z,
                                    reward=reward, residual=cfg.residual_critic)
        pred = self.sf.heads(obs, action, z_hat)
        psi_loss = (pred.psi - targets.psi).pow(2).sum(-1).mean()
        loss, res_loss = psi_loss, None
        if cfg.residual_critic:
            # psi (summed over d feature dims) and the scalar residual live in different units; each
            # is divided by a running mean of its own size so the shared trunk serves both.
            res_loss = (pred.residual - targets.residual).pow(2).mean()
            scale = self._loss_scale
            scale.lerp_(torch.stack([psi_loss.detach(), res_loss.detach()]), 0.01 if self.updates else 1.0)
            loss = psi_loss / scale[0].clamp_min(1e-8) + cfg.residual_weight * res_loss / scale[1].clamp_min(1e-8)
        self.sf_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.sf_opt.step()
        with torch.no_grad():
            q_pred = pred.psi @ z + (pred.residual if cfg.residual_critic else 0.0)
            stats.add_critic(psi_loss.detach(), None if res_loss is None else res_loss.detach(),
                             (q_pred - targets.q).pow(2).mean())

        self.updates += 1
        if cfg.train_actor and self.updates > cfg.actor_warmup and self.updates % cfg.actor_delay == 0:
            action_now = self.actor(obs, z_hat)
            q = self.sf.value(obs, action_now, z_hat, z, residual=cfg.residual_critic).min(0).values
            actor_loss = -q.mean()
            if self.actor_start is not None:
                # TD3+BC's form: the value term in units of its own size, plus the pull towards the start
                with torch.no_grad():
                    action_start = self.actor_start(obs, z_hat)
                actor_loss = (actor_loss / q.abs().mean().detach().clamp_min(1e-6)
                              + cfg.actor_anchor * (action_now - action_start).pow(2).mean())
            actor_only_step(self.actor_opt, actor_loss, self._actor_params)
            stats.add_actor(actor_loss.detach())
            polyak_params(*self._polyak_actor, cfg.tau)
        polyak_params(*self._polyak_sf, cfg.tau)

    def pose_scale(self) -> np.ndarray:
        """The observation spread a held pose is measured against: the prior buffer's std per entry."""
        return self.actor.obs_scale.detach().cpu().numpy()

    def _held_pose(self, online: OnlineBuffer, length: int) -> bool:
        """Whether the episode that just ended (its last rows in ``online``) held a pose (one copy of at
        most ``hold_window`` rows per episode; nothing per step)."""
        window = self.cfg.hold_window
        if length < window:
            return False
        rows = torch.arange(online.pos - window, online.pos, device=online.next_obs.device) % online.capacity
        return holds_pose(online.next_obs.index_select(0, rows).cpu().numpy(), self.pose_scale(), window,
                          self.cfg.hold_range)

    def _probe_start(self, env: Any, index: int) -> np.ndarray:
        """Restart the episode just begun from probe start ``index`` (the env reset with seed + index).

        The env's random stream is put back afterwards, so the training episodes between probes start
        where they would have. The first probe of the first copy needs no restart: the run's first
        reset already used the seed itself."""
        stream = env.unwrapped.np_random
        obs_np, _ = env.reset(seed=self.seed + index)
        env.unwrapped.np_random = stream
        return obs_np

    def _make_keeper(self, budget: int) -> KeepBest | ProbingKeepBest | None:
        cfg = self.cfg
        if not cfg.keep_best_window:
            return None
        if cfg.keep_best_probe_every:
            final_steps = cfg.keep_best_window * cfg.keep_best_probe_steps
            final_at = budget - final_steps if cfg.keep_best_probe_final and budget > final_steps else None
            return ProbingKeepBest(cfg.keep_best_window, cfg.keep_best_probe_every, self.networks_state,
                                   cfg.keep_best_probe_steps, final_at=final_at, margin=cfg.keep_best_margin)
        return KeepBest(cfg.keep_best_window, self.networks_state)

    def networks_state(self) -> tuple[dict, dict, SkillFit]:
        """A copy of what the returned policy and checkpoint are made of (the actor, psi and the skill)."""
        def copy_of(module: torch.nn.Module) -> dict:
            return {k: v.detach().clone() for k, v in module.state_dict().items()}

        return copy_of(self.actor), copy_of(self.sf), self.fit

    def restore(self, state: tuple[dict, dict, SkillFit]) -> None:
        actor, sf, fit = state
        self.actor.load_state_dict(actor)
        self.sf.load_state_dict(sf)
        self.fit = fit

    def refit(self, online: OnlineBuffer, start: int, stop: int) -> None:
        if stop > start:
            self.fit = refit_skill(self.fit, online.phi_next[start:stop], online.reward[start:stop], self.cfg.ridge)

    # ------------------------------------------------------------------ the loop

    def train(self, budget: int, progress: Callable[[int], None] | None = None) -> FineTuneResult:
        cfg, device, task = self.cfg, self.device, self.task
        env = task.make_env()
        scale = self.scale
        online = OnlineBuffer(min(budget, cfg.online_capacity), task.obs_dim, task.act_dim, self.d, device)
        learning_starts = min(cfg.batch_size, max(budget // 10, 1))
        stats = UpdateStats(device)  # summed on the device, read once per 1000 steps
        episodes: list[dict[str, float]] = []
        curve: list[dict[str, float]] = []
        fits: list[dict[str, float]] = [dict(self.initial_fit, env_steps=0)]
        obs_np, _ = env.reset(seed=self.seed)
        obs = torch.as_tensor(obs_np, dtype=torch.float32, device=device)
        ep_return, ep_len, last_fit = 0.0, 0, 0
        probe = PoseProbe(cfg.pose_probe_every, cfg.hold_window)
        keeper = self.keeper = self._make_keeper(budget)
        prober = SnapshotActor(self.actor) if isinstance(keeper, ProbingKeepBest) else None
        signals: list[dict[str, np.ndarray]] = []  # this episode's fitness signals (only with a keeper)
        if keeper is not None:
            keeper.episode_started(0)
        start = window_start = time.perf_counter()
        for step in range(1, budget + 1):
            if ep_len == 0 and self._noise_rng is not None:
                self._episode_noise = EpisodeNoise(cfg.noise_beta, task.act_dim, self._noise_rng, episode_length(env))
            if prober is not None and keeper.acting:
                a = prober.act(obs, keeper.probing)
            else:
                a = self.act(obs, noise=not probe.active)
            env_action = scale.to_env(a.cpu().numpy())
            next_np, env_r, terminated, truncated, info = env.step(env_action)
            r, _ = self.reward.step_reward(env, next_np, env_action, info)
            if keeper is not None:
                signals.append(task.read_signals(env, next_np, env_action, dict(info, env_reward=float(env_r))))
                if prober is not None and keeper.part_done(ep_len + 1) and not (terminated or truncated):
                    keeper.probe_part_ended(task.fitness(stack_steps(signals)))  # noise from here on
                    truncated = keeper.next_part_now()  # the final probe's parts follow one another
                if prober is not None and keeper.final_due(step) and not (terminated or truncated):
                    truncated = True  # cut here: the budget's last steps probe the networks of now
            next_obs = torch.as_tensor(next_np, dtype=torch.float32, device=device)
            with torch.no_grad():
                phi_next = self.prior.features(next_obs[None])[0]
            online.add(obs, a, next_obs, phi_next, r, terminated, truncated)
            ep_return += r
            ep_len += 1
            if probe.active and probe.due_check(ep_len):
                probe.observe(step, ep_len, self._held_pose(online, ep_len))
            if terminated or truncated:
                self.reward.end_episode()
                episodes.append({"env_steps": step, "return": ep_return, "length": ep_len,
                                 "held_pose": self._held_pose(online, ep_len)})
                if keeper is not None:
                    episodes[-1]["fitness"] = task.fitness(stack_steps(signals))
                    keeper.episode_ended(episodes[-1]["fitness"])
                    signals.clear()
                probe.episode_ended(step, ep_len)
                next_np, _ = env.reset()
                next_obs = torch.as_tensor(next_np, dtype=torch.float32, device=device)
                ep_return, ep_len = 0.0, 0
            obs = next_obs
            if step >= learning_starts:
                for _ in range(cfg.updates_per_step):
                    self.update(online, stats)
            # no refit at the budget's last step, nor once an online row is overwritten (docs/adapt.md)
            if step % cfg.refit_every == 0 and step < budget and not online.wrapped:
                self.refit(online, last_fit, online.size)
                last_fit = online.size
                fits.append(dict(self.fit.to_dict(), env_steps=step))
            if keeper is not None and ep_len == 0 and step < budget:
                keeper.episode_started(step)  # after this step's update and refit: what the next episode runs
                if cfg.keep_best_probe_same_starts and keeper.acting:
                    obs = torch.as_tensor(self._probe_start(env, keeper.probe_index), dtype=torch.float32,
                                          device=device)
            if step % 1000 == 0 or step == budget:
                now = time.perf_counter()
                curve.append({"env_steps": step, **stats.window(),
                              "steps_per_s": 1000 / max(now - window_start, 1e-9) if step % 1000 == 0 else None})
                window_start = now
            if progress is not None:
                progress(1)
        if ep_len:
            self.reward.end_episode()
            if prober is not None:
                keeper.budget_ended(lambda: task.fitness(stack_steps(signals)))
        env.close()
        kept = None if keeper is None else keeper.choice()
        if kept is not None:
            self.restore(kept.state)
        wall = time.perf_counter() - start
        metrics = {
            "learner": SF_KIND,
            "episodes": episodes,
            "curve": curve,
            "skill_fits": fits,
            "env_steps": budget,
            "updates": self.updates,
            "wall_time_s": wall,
            "steps_per_s": budget / max(wall, 1e-9),
            "offline_rows": len(self.offline),
            "offline_per_batch": self.n_off,
            "held_episodes": sum(bool(e["held_pose"]) for e in episodes),
            "pose_probes": probe.records,
            "start": self.start,
        }
        if keeper is not None:
            set_by = "probe_on_falls" if self.keeper_from_preset else "settings"
            metrics["keep_best"] = dict(keeper.summary(kept), set_by=set_by)
        return FineTuneResult(actor=self.actor, sf=self.sf, fit=self.fit, metrics=metrics)


def one_step_rows(rows: Any, idx: torch.Tensor, gamma: float) -> list[torch.Tensor]:
    """Rows ``idx`` of an online or relabeled buffer as :meth:`SFFineTuner._batch` returns them, with
    ``not_done`` turned into the one-step bootstrap's discount (gamma, 0 after a termination)."""
    out = [col.index_select(0, idx) for col in (rows.obs, rows.action, rows.next_obs, rows.phi_next, rows.reward,
                                                 rows.not_done)]
    out[5] = gamma * out[5]
    return out


def starting_point(config: AdaptConfig, skill_r2: float) -> str:
    """Where a child without a parent starts: "prior" (pi0/psi0) or "fresh" networks on the prior's phi.

    "auto" inherits pi0/psi0 only when the features express the reward well (skill-fit R^2 at least
    ``prior_min_r2``): measured at CPU scale, pi0/psi0 gave a head start on a reward inside the
    features' span and got stuck on one the features could be gamed on (benchmarks/RESULTS.md).
    """
    if config.initial_policy == "auto":
        return "prior" if skill_r2 >= config.prior_min_r2 else "fresh"
    return config.initial_policy


def fresh_networks(actor: torch.nn.Module, sf: torch.nn.Module) -> tuple[torch.nn.Module, torch.nn.Module]:
    """Newly initialised actor and psi of the same sizes, keeping the prior's observation normaliser."""
    from forge.prior import Actor, SuccessorFeatures

    shapes = network_shapes(actor, sf)
    device = actor.obs_loc.device
    new_actor, new_sf = Actor(**shapes["actor"]).to(device), SuccessorFeatures(**shapes["sf"]).to(device)
    new_actor.set_normaliser(actor.obs_loc, actor.obs_scale)
    new_sf.set_normaliser(sf.obs_loc, sf.obs_scale)
    return new_actor, new_sf
