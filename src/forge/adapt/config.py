"""Downstream adaptation settings, with presets for these small CPU machines and for the paper's scale."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from forge.errors import ConfigError
from forge.fields import check_field_types, require

if TYPE_CHECKING:
    from forge.tasks.spec import TaskSpec


@dataclass(frozen=True)
class AdaptConfig:
    """Settings for fine-tuning one candidate (FORGE learner) or training SB3 SAC (baselines).

    ``offline_fraction`` is the share of each minibatch drawn from the relabeled prior buffer. The
    paper uses 0.5, and so does the ``cpu`` preset: those rows show the critic states the child's own
    policy does not visit (running, falling) under the child's reward, which is what gets a child
    out of a still pose (see ``benchmarks/RESULTS.md``, "Fine-tuning settings on the v2 prior").
    """

    # FORGE fine-tuning
    batch_size: int = 256
    """Transitions per gradient update (online and relabeled rows together)."""
    lr: float = 3e-4
    """Adam learning rate of psi (with the residual head) and of the actor."""
    gamma: float = 0.98
    """Discount of psi's TD target and of the residual critic."""
    tau: float = 0.01
    """Polyak rate of the target networks."""
    noise_std: float = 0.2
    """Std of the Gaussian exploration noise on actions in [-1, 1], and of TD3's target smoothing."""
    noise_clip: float = 0.3
    """Clip of the target-smoothing noise."""
    noise_beta: float = 0.0
    """FORGE learner: the colour of its exploration noise, power falling as 1/f^beta over frequency f
    (0 white, independent at every step, as before; 1 pink; 2 red). One sequence per training episode,
    drawn from a generator of the run's seed, at the spread ``noise_std``: successive perturbations are
    correlated, so the noise moves the body somewhere instead of shaking it (docs/adapt.md, "Coloured
    exploration noise"). The target smoothing stays white."""
    actor_delay: int = 2
    """Critic updates per actor update (TD3's delay; 1 updates the actor at every step)."""
    updates_per_step: int = 1
    """FORGE learner: gradient updates per env step once learning starts (the update-to-data ratio).
    More learns more from each env step the budget pays for, at that many times the update cost;
    ``actor_delay`` counts these updates, so ``actor_delay = updates_per_step`` keeps one actor
    update per env step."""
    n_step: int = 1
    """FORGE learner: the child's own rows learn from n-step returns. psi's target sums the next n
    features phi~ (and the residual's the next n rewards' residuals), discounted, and bootstraps from
    the n-th next state; a row fewer than n steps before its episode's end, or before the newest row,
    sums what there is. Relabeled prior rows stay one-step (they are a subsample, not episodes in
    order). Longer returns carry a reward back n steps per update, which early fine-tuning on a body
    that falls within 100 steps may need; they are biased by the exploration noise of the steps they
    sum (docs/adapt.md, "n-step returns"). 1: one-step TD, as before."""
    offline_fraction: float = 0.5
    """Share of each minibatch drawn from the relabeled prior buffer (see the class docstring)."""
    relabel_size: int = 100_000
    """Prior-buffer transitions relabeled with the candidate reward (the skill fit and the offline rows)."""
    relabel_task_states: bool = False
    """On a task that says which states its episodes can be in (``TaskSpec.task_states``): relabel only
    prior rows that start in one, and mark a row whose next state is outside as terminal, so neither
    the skill fit nor the critic learns from states the task ends on (the humanoid's buffer is three
    quarters floor, which ``humanoid-locomotion`` never visits). Off by default: on the humanoid it
    lifts the skill fit's R^2 from -8.5 to 0.80 and the zero-shot skill, and lowers the fine-tuned
    policy at 10K env steps (docs/adapt.md, "Relabeling only the task's own states")."""
    residual_critic: bool = True
    """Learn Q_res, the part of r that phi~^T z* misses, as one more output of psi's network."""
    residual_weight: float = 1.0
    """Weight of the residual loss beside psi's (each divided by a running mean of its own size)."""
    actor_warmup: int = 0
    """FORGE learner: critic updates (one per env step) before the actor's first update. Until then the
    actor stays the one it started from (pi0's zero-shot skill, or the parent's policy) while psi and
    the residual learn the child's reward on the child's own states; 0 updates the actor from the start."""
    actor_anchor: float = 0.0
    """FORGE learner: weight of a pull of the actor's actions towards those of the actor it started
    from (TD3+BC's form: the value term divided by its mean size, plus this weight times the squared
    action difference on the batch's states). Keeps a good zero-shot skill while the critic adapts;
    0 (the default) leaves the actor free."""
    train_actor: bool = True
    """False: policy evaluation only (diagnostics, value-error measurements)."""
    initial_policy: str = "prior"
    """What a child without a parent starts from: "prior" (pi0 and psi0, the paper's rule), "fresh"
    (new actor and psi networks of the prior's sizes, on the prior's frozen features phi) or "auto"
    (pi0/psi0 when the skill fit's R^2 reaches ``prior_min_r2``, fresh otherwise). See
    benchmarks/RESULTS.md for what each start learned at CPU scale (R^2 did not predict it)."""
    prior_min_r2: float = 0.8
    """The ``auto`` start's threshold on the skill fit's R^2."""
    refit_every: int = 1000
    """Env steps between refits of z* on relabeled plus online rows."""
    ridge: float = 1e-6
    """Ridge term of the least-squares skill fit z* = (Phi^T Phi + ridge I)^-1 Phi^T r."""
    skill_intercept: bool = False
    """Fit r ~ phi~^T z + b instead of phi~^T z (see forge.adapt.skill); b moves no action."""
    online_capacity: int = 1_000_000
    """Largest online buffer (a child's own transitions)."""
    hold_window: int = 100
    """A training or evaluation episode "holds a pose" (``forge.tasks.holding``) when it lasted this many
    steps and its last ``hold_window`` observations stayed within ``hold_range`` prior-buffer stds."""
    hold_range: float = 1.0
    """See ``hold_window``: how far (in stds of the prior's buffer) an entry may range in a held pose."""
    pose_probe_every: int = 0
    """FORGE learner: every this many env steps, the next training episode begins with the deterministic
    policy (the one evaluation runs) and switches to noisy actions once it holds a pose, or after
    ``2 * hold_window`` steps if it does not. 0: never. Noisy episodes never reach the pose the
    deterministic policy settles in, so without probes its states never enter the buffer
    (docs/adapt.md, "Holding a pose")."""
    keep_best_window: int = 0
    """FORGE learner: 0 returns the networks as they are at the end of the budget. k >= 1 copies the
    networks at the start of every training episode, scores each copy by the mean task fitness of the
    k training episodes from there on (collected anyway, with exploration noise: no extra env step),
    and returns an earlier copy when it scored strictly above the last complete window
    (``forge.adapt.keep_best``; docs/adapt.md, "Keeping the best networks")."""
    keep_best_probe_every: int = 0
    """FORGE learner, with ``keep_best_window = k``: 0 scores copies by noisy training episodes as above.
    P >= 1 copies the networks only at the start and then every P env steps, and scores each copy by
    the next k training episodes, acted by that frozen copy without noise (the policy evaluation runs);
    the best-scored copy is returned. Those episodes are in the budget and train the learner like any
    other. Not with ``pose_probe_every``."""
    keep_best_probe_steps: int = 0
    """With ``keep_best_probe_every``: a probe acts for the first this many steps of its episode (their
    fitness scores it), then the episode goes on with noise. 0: the whole episode."""
    keep_best_probe_same_starts: bool = False
    """With ``keep_best_probe_every``: the j-th probe episode of every copy starts from the same state
    (the env reset with the fine-tuning seed + j), so copies are compared on the same starts rather
    than each on a start of its own; the other episodes' starts follow their own stream as before."""
    keep_best_probe_final: bool = False
    """With ``keep_best_probe_every`` and ``keep_best_probe_steps = L``: the last k * L env steps of the
    budget probe the networks of that moment (the running training episode is cut for it), so the
    networks trained after the last scheduled probe can be returned too; without it the newest copy
    a child can return is the one probed last, up to P env steps before the end."""
    keep_best_margin: float = 0.0
    """With ``keep_best_probe_every``: a later copy replaces the one held so far (the start, until one
    replaces it) only when its probe scores more than this above the held one's, in the task fitness's
    own units; 0: the best-scored copy, the newest of equal ones. One short probe ranks copies that
    differ by less than its noise by chance; a margin of about that noise (the spread of one copy's
    probe over starts) keeps a good start from being traded for a luckier probe (docs/adapt.md,
    "A margin for the held copy")."""
    probe_on_falls: bool = False
    """FORGE learner, on a task whose episodes can end on a fall (``TaskSpec.ends_on_fall``) and with no
    keeper set (``keep_best_window``, ``keep_best_probe_every`` and ``pose_probe_every`` all 0): score
    copies by short deterministic probes from the same starts, :data:`FALL_PROBING`. On such bodies
    noisy training episodes end wherever the noise trips the body, which ranks neither the networks
    nor their copies, and fine-tuning can lose a skill the prior already had; on a body that cannot
    fall a probed quarter of the budget without noise only costs (docs/adapt.md, "The cpu preset on
    bodies that fall"). The ``cpu`` preset sets it."""
    # SB3 SAC baselines (REvolve-auto, inherit-only)
    sac_lr: float = 3e-4
    """SB3 SAC learning rate."""
    sac_batch_size: int = 256
    """SB3 SAC minibatch size."""
    sac_gamma: float = 0.99
    """SB3 SAC discount."""
    sac_tau: float = 0.005
    """SB3 SAC Polyak rate."""
    sac_hidden: int = 256
    """Width of SB3 SAC's two hidden layers (actor and critics)."""
    sac_learning_starts: int = 5000
    """Random-action steps before SB3 SAC learns (capped at a fifth of the budget)."""
    sac_chunk: int = 5000
    """Env steps per SB3 ``learn`` call; progress and checkpoints happen between chunks."""
    # evaluation and runtime
    eval_episodes: int | None = None
    """Deterministic evaluation episodes for the fitness; None: the task's own number."""
    eval_seed: int = 10_000
    """Seed of the first evaluation episode (the same for every candidate, so fitness compares)."""
    device: str = "auto"
    """auto (cuda when torch sees a GPU), cpu, cuda or cuda:N."""
    torch_threads: int | None = None
    """Torch intra-op threads; None: what the executor set for the cores the candidate holds."""
    progress: bool = False
    """Show a progress bar while training (single candidates from the command line)."""

    def __post_init__(self) -> None:
        check_field_types(self, "adapt.")
        for name in ("lr", "sac_lr", "residual_weight"):
            require(getattr(self, name) > 0, f"adapt.{name}", "be positive", getattr(self, name))
        for name in ("gamma", "sac_gamma"):
            require(0.0 < getattr(self, name) < 1.0, f"adapt.{name}", "lie strictly between 0 and 1", getattr(self, name))
        for name in ("tau", "sac_tau"):
            require(0.0 < getattr(self, name) <= 1.0, f"adapt.{name}", "lie in (0, 1]", getattr(self, name))
        require(self.hold_window >= 2, "adapt.hold_window", "be at least 2", self.hold_window)
        require(self.hold_range > 0, "adapt.hold_range", "be positive", self.hold_range)
        require(self.pose_probe_every >= 0, "adapt.pose_probe_every", "be 0 or more", self.pose_probe_every)
        require(self.keep_best_window >= 0, "adapt.keep_best_window", "be 0 or more", self.keep_best_window)
        require(self.keep_best_probe_every >= 0, "adapt.keep_best_probe_every", "be 0 or more",
                self.keep_best_probe_every)
        require(self.keep_best_probe_steps >= 0, "adapt.keep_best_probe_steps", "be 0 or more",
                self.keep_best_probe_steps)
        if self.keep_best_probe_every and not self.keep_best_window:
            raise ConfigError("adapt.keep_best_probe_every needs adapt.keep_best_window >= 1 (the number of "
                              "deterministic episodes that score each copy)")
        if self.keep_best_probe_same_starts and not self.keep_best_probe_every:
            raise ConfigError("adapt.keep_best_probe_same_starts needs adapt.keep_best_probe_every >= 1 (it sets "
                              "where the probe episodes start)")
        if self.keep_best_probe_final and not (self.keep_best_probe_every and self.keep_best_probe_steps):
            raise ConfigError("adapt.keep_best_probe_final needs adapt.keep_best_probe_every >= 1 and "
                              "adapt.keep_best_probe_steps >= 1 (the final probe takes the budget's last "
                              "keep_best_window * keep_best_probe_steps env steps)")
        require(self.keep_best_margin >= 0, "adapt.keep_best_margin", "be 0 or more", self.keep_best_margin)
        if self.keep_best_margin and not (self.keep_best_probe_every or self.probe_on_falls):
            raise ConfigError("adapt.keep_best_margin needs a probing keeper: adapt.keep_best_probe_every >= 1, "
                              "or adapt.probe_on_falls on a task that can fall (it compares the probe scores "
                              "of copies)")
        if self.keep_best_probe_every and self.pose_probe_every:
            raise ConfigError("adapt.keep_best_probe_every and adapt.pose_probe_every both take over training "
                              "episodes with the deterministic policy; set one of them")
        require(self.actor_warmup >= 0, "adapt.actor_warmup", "be 0 or more", self.actor_warmup)
        require(self.actor_anchor >= 0, "adapt.actor_anchor", "be 0 or more", self.actor_anchor)
        require(0.0 <= self.noise_beta <= 2.0, "adapt.noise_beta", "lie in [0, 2] (0 white noise, 1 pink, 2 red)",
                self.noise_beta)
        for name in ("noise_std", "noise_clip", "ridge", "sac_learning_starts"):
            require(getattr(self, name) >= 0, f"adapt.{name}", "be 0 or more", getattr(self, name))
        for name in ("online_capacity", "sac_hidden"):
            require(getattr(self, name) >= 1, f"adapt.{name}", "be at least 1", getattr(self, name))
        if self.eval_episodes is not None:
            require(self.eval_episodes >= 1, "adapt.eval_episodes", "be at least 1", self.eval_episodes)
        if self.torch_threads is not None:
            require(self.torch_threads >= 1, "adapt.torch_threads", "be at least 1", self.torch_threads)
        if not 0.0 <= self.offline_fraction <= 1.0:
            raise ConfigError(f"offline_fraction must be in [0, 1], got {self.offline_fraction}")
        for name in ("batch_size", "relabel_size", "refit_every", "actor_delay", "updates_per_step", "n_step",
                     "sac_batch_size", "sac_chunk"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.initial_policy not in ("prior", "fresh", "auto"):
            raise ConfigError(f"initial_policy must be 'prior', 'fresh' or 'auto', got {self.initial_policy!r}")
        if not 0.0 <= self.prior_min_r2 <= 1.0:
            raise ConfigError(f"prior_min_r2 must be in [0, 1], got {self.prior_min_r2}")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ConfigError(f"device must be auto, cpu or cuda[:N], got {self.device!r}")

    @classmethod
    def from_preset(cls, name: str = "cpu", **overrides: Any) -> "AdaptConfig":
        if name not in PRESETS:
            raise ConfigError(f"unknown adapt preset {name!r}; choose one of {', '.join(PRESETS)}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(f"unknown adapt setting(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(PRESETS[name], **overrides)

    def for_task(self, task: "TaskSpec") -> "AdaptConfig":
        """The settings a fine-tuning on ``task`` runs with: these, plus :data:`FALL_PROBING` where
        ``probe_on_falls`` applies (see there). Anything the user set for the keeper wins; a
        ``keep_best_margin`` acts on whichever probing keeper results, and is an error where none does."""
        keeper_set = self.keep_best_window or self.keep_best_probe_every or self.pose_probe_every
        resolved = self
        if self.probe_on_falls and task.ends_on_fall and not keeper_set:
            resolved = dataclasses.replace(self, **FALL_PROBING)
        if resolved.keep_best_margin and not resolved.keep_best_probe_every:
            why = ("the keeper set here does not probe" if keeper_set else
                   f"task {task.name!r} cannot fall, so probe_on_falls adds no probing keeper for it to act on")
            raise ConfigError(f"adapt.keep_best_margin is set but {why}; set adapt.keep_best_probe_every (with "
                              f"adapt.keep_best_window) or leave the margin at 0")
        return resolved

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def recorded(self) -> dict[str, Any]:
        """These settings as a JSON results line holds them (tuples as lists), for :func:`settings_changed`."""
        return json.loads(json.dumps(self.to_dict()))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "AdaptConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown adapt setting(s) {unknown}; known: {sorted(known)}")
        return cls(**data)


FALL_PROBING: dict[str, Any] = {"keep_best_window": 1, "keep_best_probe_every": 1000, "keep_best_probe_steps": 250,
                                "keep_best_probe_same_starts": True}
"""The keeper of ``probe_on_falls``: every 1000 env steps a copy of the networks, scored by the fitness of
the first 250 steps of one deterministic episode from the same start as every other copy's probe; the
best-scored copy is returned. Chosen across the measured suite (benchmarks/RESULTS.md, "Probes from the
same starts" and "One preset for the suite"): against SB3 SAC it met the 10K target on both priors of
Walker2d and of Ant, where the preset without it missed on Walker2d and on one Ant prior, and it was the
best setting measured on the humanoid."""

PRESETS: dict[str, AdaptConfig] = {
    # Measured on a 2-core machine (benchmarks/RESULTS.md, "Making the prior pay"): on a cheetah prior
    # whose exploration covers upright running, pi0/psi0 fine-tuned at lr 1e-3 with half of every
    # minibatch from the relabeled buffer runs at 2.0-3.0 m/s after 5K steps on both velocity starters,
    # ahead of fresh networks and SB3 SAC at every checkpoint to 20K; so the paper's rule (every
    # generation-0 child starts from pi0/psi0) and its offline share are the defaults here too.
    # The actor follows every critic step, on minibatches of 128: per env step that learns more than
    # TD3's delay at batch 256, and per second it costs less; with it every quickstart seed's
    # generation 0 passes 2.5 m/s (RESULTS, "The actor at every step, on minibatches of 128").
    # On bodies that fall the keeper of FALL_PROBING joins them (the cheetah cannot fall: it never does).
    "cpu": AdaptConfig(lr=1e-3, offline_fraction=0.5, initial_policy="prior", relabel_size=100_000,
                       batch_size=128, actor_delay=1, probe_on_falls=True),
    "paper": AdaptConfig(lr=1e-4, batch_size=1024, offline_fraction=0.5),
}


def settings_changed(recorded: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """``"name old -> new"`` for each setting a finished cell recorded (:meth:`AdaptConfig.recorded`) that
    the code would now give it otherwise, sorted by name. A study's cell keys hold the settings asked for
    (``--set``, a candidate's overrides), not what a preset or its rule for a task resolves them to, so a
    resumed study compares these before it puts new cells beside old ones. Settings added since the cell
    was recorded are not compared: their defaults keep what ran before."""
    return [f"{k} {recorded[k]!r} -> {now[k]!r}" for k in sorted(recorded.keys() & now.keys()) if recorded[k] != now[k]]
