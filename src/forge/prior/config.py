"""Pretraining settings: one frozen dataclass with three nested groups and two presets.

``cpu`` keeps the networks small so that exploration plus pretraining of the cheetah prior takes
minutes on two shared cores; ``paper`` uses the reference paper's sizes (hidden 1024, batch 1024,
1M gradient steps) and is meant for a GPU. The settings of the successor-feature agent and the ones
everything shares sit at the top; the HILP features' are in ``phi``, the exploration agent's in
``explore`` and its novelty model's in ``rnd``. A setting is named by its path (``explore.steps``,
``phi.lr``, ``batch_size``) in ``--set``, in :meth:`PriorConfig.replace` and in the ``config.json``
a prior directory holds, so a prior always says how it was made.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from forge.errors import ConfigError
from forge.fields import check_field_types, parse_assignment

BUFFER_VARIANTS = ("rnd", "expert", "rnd+expert")


@dataclass(frozen=True)
class HILPConfig:
    """The temporal-distance features phi (``phi.*``): expectile value learning on goal-reaching."""

    hidden_dim: int = 256
    lr: float = 5e-4
    tau: float = 0.005
    expectile: float = 0.5
    p_future_goal: float = 0.625
    geom_p: float = 0.99
    mean_momentum: float = 0.005  # EMA rate of the feature mean mu (frozen at the end)
    bound_targets: int = 1  # 1: clip bootstrapped values at -1/(1-gamma), the least a value can be; 0: do not
    loss: str = "huber"  # huber (errors beyond one step of distance pull linearly) or mse (plain expectile regression)
    inputs: str = ""  # the observation columns phi reads: "0:45", "0:22,30" (ends exclusive) or layout names; "" all

    def __post_init__(self) -> None:
        check_field_types(self, "phi.")
        input_columns(self.inputs)  # raises on a malformed spec
        for name in ("p_future_goal", "expectile"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"phi.{name} must lie in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.geom_p < 1.0:
            raise ConfigError(f"phi.geom_p must lie strictly between 0 and 1, got {self.geom_p}")
        if self.loss not in ("mse", "huber"):
            raise ConfigError(f"phi.loss must be mse or huber, got {self.loss!r}")
        if self.bound_targets not in (0, 1):
            raise ConfigError(f"phi.bound_targets must be 0 or 1, got {self.bound_targets}")


def input_columns(spec: str, obs_dim: int | None = None,
                  layout: Mapping[str, Sequence[int]] | None = None) -> list[int] | None:
    """The columns a ``phi.inputs`` spec names, in order (None for "": every column).

    A spec is a comma-separated list of column indices, ``start:end`` ranges (end exclusive, as in
    Python) and names of the body's observation layout (``forge coverage`` and a prior's manifest list
    them): ``0:45`` and ``torso_z,torso_quat_wxyz,torso_linear_velocity,torso_angular_velocity,
    joint_angles,joint_velocities`` are the same humanoid columns. Names are checked against
    ``layout`` and columns against ``obs_dim`` where they are given; without them only the form is.
    """
    if not spec.strip():
        return None
    columns: list[int] = []
    for raw in spec.split(","):
        part = raw.strip()
        bounds = part.split(":")
        if part.isidentifier():
            if layout is None and obs_dim is None:
                continue  # the form is right; the name is looked up once the body is known
            if layout is None or part not in layout:
                names = ", ".join(layout) if layout else "none known here"
                raise ConfigError(f"phi.inputs names {part!r}, which is not in this body's observation layout "
                                  f"(its names: {names}); or give columns as start:end")
            columns.extend(range(*layout[part]))
            continue
        try:
            if len(bounds) == 1:
                columns.append(int(bounds[0]))
            elif len(bounds) == 2:
                start, end = int(bounds[0]), int(bounds[1])
                if end <= start:
                    raise ValueError
                columns.extend(range(start, end))
            else:
                raise ValueError
        except ValueError:
            raise ConfigError(f"phi.inputs: {part!r} is neither a column index, a start:end range with end > start "
                              f"nor a name of the observation layout (the spec was {spec!r})") from None
    if columns and (min(columns) < 0 or len(set(columns)) != len(columns)):
        raise ConfigError(f"phi.inputs names a negative or repeated column: {spec!r}")
    if columns and obs_dim is not None and max(columns) >= obs_dim:
        raise ConfigError(f"phi.inputs names column {max(columns)}, and the observation has {obs_dim} (0 to {obs_dim - 1})")
    return columns


@dataclass(frozen=True)
class RNDConfig:
    """The novelty model (``rnd.*``): a predictor trained to imitate a frozen random network."""

    hidden: int = 256
    out: int = 128
    lr: float = 1e-4
    obs_clip: float = 5.0  # normalised observations are clipped to +-obs_clip before both networks

    def __post_init__(self) -> None:
        check_field_types(self, "rnd.")
        if self.hidden < 1 or self.out < 1 or self.obs_clip <= 0:
            raise ConfigError("rnd.hidden and rnd.out must be >= 1 and rnd.obs_clip positive")


RESTART_PICKS = ("novel", "oldest")
"""How a restart chooses among its pool of stored states (``explore.restart_pick``, docs/prior.md)."""


@dataclass(frozen=True)
class ExploreConfig:
    """The exploration agent and loop (``explore.*``): TD3 on RND novelty, episode by episode."""

    steps: int = 30_000
    seed_steps: int = 4000  # uniform random actions first
    hidden_dim: int = 256
    lr: float = 3e-4
    batch_size: int = 256
    update_every: int = 1  # gradient steps happen every this many env steps (after seed_steps)
    updates_per_step: int = 1  # explorer gradient steps at each of those env steps, each on its own batch (RND: one)
    gamma: float = 0.99
    noise_std: float = 0.2
    noise_beta: float = 0.0  # the action noise's colour: power ~ 1/f^beta (0 white, 1 pink, 2 red); see action_noise
    episode_steps: int = 0  # cut exploration episodes after this many steps (0 -> the env's own length)
    truncate_stuck: int = 1  # 1: cut an episode where the embodiment says it is stuck (an upside-down cheetah); 0: never
    restart_prob: float = 0.0  # chance an episode (after seed_steps) starts from a stored state instead of a reset
    restart_pool: int = 256  # stored states drawn for a restart; the one restart_pick prefers is where the episode starts
    restart_pick: str = "novel"  # "novel": the most novel of the pool (RND error); "oldest": the one longest up since a reset
    restart_margin: int = 10  # a restart begins only at a state this many steps or more before its episode's fall
    novelty_cut_steps: int = 0  # cut an episode once its last N states were all familiar (0: never)
    novelty_cut_frac: float = 0.25  # "familiar": mean novelty of those N below this fraction of the recent mean
    alive_bonus: float = 0.0  # added to the novelty of every step that does not end the episode by termination
    task_termination: int = 0  # 1: episodes end where the body's tasks end theirs (a humanoid's fall); 0: as the embodiment explores

    def __post_init__(self) -> None:
        check_field_types(self, "explore.")
        if self.steps < 0 or self.episode_steps < 0 or self.seed_steps < 0:
            raise ConfigError("explore.steps, explore.seed_steps and explore.episode_steps must be >= 0")
        if self.batch_size < 2 or self.update_every < 1 or self.updates_per_step < 1 or self.hidden_dim < 1:
            raise ConfigError("explore.batch_size must be >= 2, explore.update_every, explore.updates_per_step and "
                              "explore.hidden_dim >= 1")
        for name in ("truncate_stuck", "task_termination"):
            if getattr(self, name) not in (0, 1):
                raise ConfigError(f"explore.{name} must be 0 or 1, got {getattr(self, name)}")
        if not 0.0 <= self.restart_prob <= 1.0:
            raise ConfigError(f"explore.restart_prob must lie in [0, 1], got {self.restart_prob}")
        if self.restart_pool < 1 or self.novelty_cut_steps < 0 or self.restart_margin < 0:
            raise ConfigError("explore.restart_pool must be >= 1, explore.restart_margin and explore.novelty_cut_steps >= 0")
        if self.restart_pick not in RESTART_PICKS:
            raise ConfigError(f"explore.restart_pick must be one of {', '.join(RESTART_PICKS)}, got {self.restart_pick!r}")
        if not 0.0 <= self.noise_beta <= 2.0:
            raise ConfigError(f"explore.noise_beta must lie in [0, 2] (0 white noise, 1 pink, 2 red), got {self.noise_beta}")
        if self.alive_bonus < 0:
            raise ConfigError(f"explore.alive_bonus must be >= 0, got {self.alive_bonus}")
        if not 0.0 < self.novelty_cut_frac < 1.0:
            raise ConfigError(f"explore.novelty_cut_frac must lie strictly between 0 and 1, got {self.novelty_cut_frac}")


GROUPS: dict[str, type] = {"phi": HILPConfig, "explore": ExploreConfig, "rnd": RNDConfig}
"""The nested groups of :class:`PriorConfig`, by the name that prefixes their settings."""


@dataclass(frozen=True)
class PriorConfig:
    """Hyperparameters of exploration (RND + TD3), HILP features and the successor-feature agent."""

    preset: str = "cpu"
    seed: int = 0
    device: str = "auto"  # "auto" -> cuda when available, else cpu
    # torch CPU threads. The sums' rounding depends on it, and RL amplifies the difference, so a fixed
    # count makes a recorded command give the same prior again (more are faster on an idle machine and
    # give another prior); 0 -> the cores not busy at start, so the prior depends on the load
    threads: int = 1

    # --- networks
    feature_dim: int = 50
    hidden_dim: int = 256  # actor and psi hidden width

    # --- successor features / actor
    lr: float = 3e-4
    sf_tau: float = 0.01
    gamma: float = 0.98
    noise_std: float = 0.2
    noise_clip: float = 0.3
    actor_update_every: int = 2  # TD3's delayed actor update (the exploration agent's too)
    bc_alpha: float = 2.5  # TD3+BC weight of the offline actor's Q term (0 disables the behaviour-cloning pull)
    # 1: a terminated buffer row ends psi's bootstrap, so for a skill whose reward phi~^T z is mostly
    # negative ending the episode (a fall) is the best it can do; 0: psi bootstraps through the row, so
    # a fall is valued by the state it reaches rather than by nothing (docs/prior.md)
    sf_terminations: int = 1
    cov_refresh: int = 1000
    cov_samples: int = 10_000
    batch_size: int = 256
    train_steps: int = 10_000

    # --- expert data
    expert_episodes: int = 100

    # --- the groups
    phi: HILPConfig = field(default_factory=HILPConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    rnd: RNDConfig = field(default_factory=RNDConfig)

    def __post_init__(self) -> None:
        check_field_types(self)
        for name, kind in GROUPS.items():
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"prior setting {name} must be of type {kind.__name__}, got {getattr(self, name)!r}; "
                                  f"set one of its values with {name}.KEY=VALUE")
        if self.feature_dim < 1 or self.hidden_dim < 1 or self.batch_size < 2:
            raise ConfigError("feature_dim, hidden_dim must be >= 1 and batch_size >= 2")
        if not 0.0 < self.gamma < 1.0:
            raise ConfigError(f"gamma must lie strictly between 0 and 1, got {self.gamma}")
        if self.train_steps < 0:
            raise ConfigError(f"train_steps must be >= 0, got {self.train_steps}")
        if self.sf_terminations not in (0, 1):
            raise ConfigError(f"sf_terminations must be 0 or 1, got {self.sf_terminations}")
        if self.device not in ("auto", "cpu") and not self.device.startswith("cuda"):
            raise ConfigError(f"device must be auto, cpu or cuda[:N], got {self.device!r}")

    # ------------------------------------------------------------------ making one

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> "PriorConfig":
        """The named preset with ``overrides`` applied, keyed as :meth:`replace` takes them."""
        if name not in PRESETS:
            raise ConfigError(f"unknown prior preset {name!r}; choose one of {', '.join(PRESETS)}")
        return cls().replace(preset=name, **PRESETS[name]).replace(**overrides)

    def replace(self, **overrides: Any) -> "PriorConfig":
        """These settings with ``overrides``, each named by its path (``batch_size``, ``explore.steps``:
        pass those as ``**{"explore.steps": 600}``), or by the flat name priors written before the
        groups existed (``explore_steps``). An unknown name, a wrong type or a value out of range is a
        :class:`ConfigError` naming the setting (the new config validates when it is made)."""
        settings = self.flat()
        for key, value in overrides.items():
            if key in GROUPS and isinstance(value, GROUPS[key]):  # a whole group: replace(phi=HILPConfig(...))
                settings.update({f"{key}.{f.name}": getattr(value, f.name) for f in dataclasses.fields(value)})
            else:
                settings[canonical(key)] = value
        return _build(type(self), settings)

    def with_strings(self, assignments: list[str] | tuple[str, ...]) -> "PriorConfig":
        """Apply ``key=value`` strings (the CLI's ``--set``, read as every config's are:
        :func:`forge.fields.parse_assignment`); a whole number given for a float setting is stored as a float."""
        kinds = setting_types()
        overrides: dict[str, Any] = {}
        for item in assignments:
            key, value = parse_assignment(item)
            key = canonical(key)
            if kinds.get(key) == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            overrides[key] = value
        return self.replace(**overrides)

    # ------------------------------------------------------------------ reading one back

    def flat(self) -> dict[str, Any]:
        """Every setting by its path: ``{"seed": 0, ..., "explore.steps": 30000, "phi.lr": 0.0005, ...}``."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in GROUPS}
        for name in GROUPS:
            group = getattr(self, name)
            out.update({f"{name}.{f.name}": getattr(group, f.name) for f in dataclasses.fields(group)})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The nested mapping ``config.json`` holds (:meth:`from_dict` reads it back)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PriorConfig":
        """The config a prior directory recorded, nested or in the flat names of earlier versions;
        settings added since it was written take the value that describes how it was made
        (:data:`BEFORE_KEYS_EXISTED`), not today's default. A key this FORGE does not know (and never
        had) is refused: the prior was made by something else."""
        settings = stored_settings(data)
        unknown = sorted(set(settings) - set(setting_types()))
        if unknown:
            raise ConfigError(f"unknown prior setting(s) {', '.join(unknown)} in a stored prior config; it was not "
                              "written by this FORGE")
        return _build(cls, settings)

    def resolved_device(self) -> str:
        from forge.device import resolve_device

        return resolve_device(self.device)


def setting_types() -> dict[str, str]:
    """Every setting's path and its annotated type (``"int"``, ``"float"``, ``"str"``)."""
    out = {f.name: str(f.type) for f in dataclasses.fields(PriorConfig) if f.name not in GROUPS}
    for name, kind in GROUPS.items():
        out.update({f"{name}.{f.name}": str(f.type) for f in dataclasses.fields(kind)})
    return out


def _build(cls: type, settings: Mapping[str, Any]) -> PriorConfig:
    """A config from settings keyed by path; an unknown path is named with the valid ones."""
    known = setting_types()
    bad = sorted(set(settings) - set(known))
    if bad:
        raise ConfigError(f"unknown prior setting(s) {', '.join(bad)}; valid settings are {', '.join(sorted(known))}")
    top = {k: v for k, v in settings.items() if "." not in k}
    for name, kind in GROUPS.items():
        prefix = f"{name}."
        top[name] = kind(**{k[len(prefix):]: v for k, v in settings.items() if k.startswith(prefix)})
    return cls(**top)


FLAT_NAMES: dict[str, str] = {
    **{f"explore_{k}": f"explore.{k}" for k in ("steps", "hidden_dim", "lr", "batch_size", "update_every", "gamma",
                                                 "noise_std", "episode_steps", "truncate_stuck")},
    "seed_steps": "explore.seed_steps",
    **{f"rnd_{k}": f"rnd.{k}" for k in ("hidden", "out", "lr")},
    "obs_clip": "rnd.obs_clip",
    **{f"phi_{k}": f"phi.{k}" for k in ("hidden_dim", "lr", "tau", "mean_momentum", "bound_targets", "loss")},
    **{k: f"phi.{k}" for k in ("expectile", "p_future_goal", "geom_p")},
}
"""The flat names of settings before they were grouped, and their paths now (priors and exploration
checkpoints written then record these names)."""

RETIRED_KEYS = frozenset({"extra"})
"""Keys older prior configs hold that no setting reads any more (ignored when read back)."""

BEFORE_KEYS_EXISTED: dict[str, Any] = {"explore.episode_steps": 0, "explore.truncate_stuck": 0,
                                        "phi.bound_targets": 0, "phi.loss": "mse", "explore.restart_prob": 0.0,
                                        "explore.restart_pool": 256, "explore.novelty_cut_steps": 0,
                                        "explore.novelty_cut_frac": 0.25, "explore.alive_bonus": 0.0,
                                        "explore.task_termination": 0, "explore.restart_margin": 10,
                                        "explore.restart_pick": "novel", "explore.updates_per_step": 1,
                                        "explore.noise_beta": 0.0, "phi.inputs": ""}
"""How a prior was made before these settings were recorded (its directory lacks them)."""


def canonical(key: str) -> str:
    """A setting's path from its path or its flat name of earlier versions."""
    return FLAT_NAMES.get(key, key)


def stored_settings(data: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a stored config records, keyed by path: nested groups and flat names both read,
    retired keys dropped, and :data:`BEFORE_KEYS_EXISTED` filling what it lacks."""
    out: dict[str, Any] = dict(BEFORE_KEYS_EXISTED)
    for key, value in data.items():
        if key in RETIRED_KEYS:
            continue
        if key in GROUPS and isinstance(value, Mapping):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[canonical(key)] = value
    return out


def changed_settings(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """Names whose values differ between two settings dicts (a key missing on one side counts), sorted:
    what a checkpoint refuses to continue under."""
    return sorted(k for k in saved.keys() | current.keys() if saved.get(k) != current.get(k))


EXPLORER_KEYS = ("seed", "noise_std", "noise_clip", "actor_update_every")
"""Besides the ``explore.*`` and ``rnd.*`` settings, those the exploration reads (the TD3 explorer
shares its target smoothing and actor delay with the successor-feature agent)."""


def exploration_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings (keyed by path, as :meth:`PriorConfig.flat` gives them) that shape the exploration
    buffer: a finished or checkpointed exploration is reused only under the same ones."""
    return {k: v for k, v in settings.items() if k.startswith(("explore.", "rnd.")) or k in EXPLORER_KEYS}


PRESETS: dict[str, dict[str, Any]] = {
    "cpu": {
        "hidden_dim": 256, "phi.hidden_dim": 256, "batch_size": 256, "lr": 3e-4, "phi.lr": 5e-4, "sf_tau": 0.01,
        "explore.steps": 30_000, "train_steps": 10_000, "explore.hidden_dim": 256, "rnd.hidden": 256, "rnd.out": 128,
        "explore.batch_size": 256, "cov_samples": 10_000, "explore.update_every": 2,
    },
    "paper": {
        "hidden_dim": 1024, "phi.hidden_dim": 1024, "batch_size": 1024, "lr": 1e-4, "phi.lr": 5e-4, "sf_tau": 0.01,
        "explore.steps": 1_000_000, "train_steps": 1_000_000, "explore.hidden_dim": 1024, "rnd.hidden": 1024,
        "rnd.out": 512, "explore.batch_size": 1024, "cov_samples": 10_000,
    },
}
