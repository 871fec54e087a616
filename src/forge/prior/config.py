"""Pretraining settings as one frozen dataclass with two presets.

``cpu`` keeps the networks small so that exploration plus pretraining of the cheetah prior takes
minutes on two shared cores; ``paper`` uses the reference paper's sizes (hidden 1024, batch 1024,
1M gradient steps) and is meant for a GPU. Every field can be overridden by name, and the fully
resolved config is written into the prior directory so a prior always says how it was made.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from forge.errors import ConfigError
from forge.fields import check_field_types, parse_assignment

BUFFER_VARIANTS = ("rnd", "expert", "rnd+expert")


def changed_settings(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """Names whose values differ between two settings dicts (a key missing on one side counts), sorted:
    what a checkpoint refuses to continue under."""
    return sorted(k for k in saved.keys() | current.keys() if saved.get(k) != current.get(k))


BEFORE_KEYS_EXISTED: dict[str, Any] = {"explore_episode_steps": 0, "explore_truncate_stuck": 0, "phi_bound_targets": 0,
                                        "phi_loss": "mse"}
"""How a prior was made before these settings were recorded (its directory lacks them)."""

RETIRED_KEYS = frozenset({"extra"})
"""Keys older prior configs hold that no setting reads any more (ignored when read back)."""

EXPLORER_KEYS = ("seed", "seed_steps", "obs_clip", "noise_std", "noise_clip", "actor_update_every")
"""Besides the ``explore_*`` and ``rnd_*`` settings, those the exploration reads (the TD3 explorer
shares its target smoothing and actor delay with the successor-feature agent)."""


def exploration_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of a settings dict that shape the exploration buffer: a finished or checkpointed
    exploration is reused only under the same ones."""
    return {k: v for k, v in settings.items() if k.startswith(("explore", "rnd")) or k in EXPLORER_KEYS}


@dataclass(frozen=True)
class PriorConfig:
    """Hyperparameters of exploration (RND + TD3), HILP features and the successor-feature agent."""

    preset: str = "cpu"
    seed: int = 0
    device: str = "auto"  # "auto" -> cuda when available, else cpu
    threads: int = 0  # torch CPU threads; 0 -> the cores this process may use

    # --- networks
    feature_dim: int = 50
    hidden_dim: int = 256  # actor, psi and phi hidden width
    phi_hidden_dim: int = 256

    # --- HILP features
    phi_lr: float = 5e-4
    phi_tau: float = 0.005
    expectile: float = 0.5
    p_future_goal: float = 0.625
    geom_p: float = 0.99
    phi_mean_momentum: float = 0.005  # EMA rate of the feature mean mu (frozen at the end)
    phi_bound_targets: int = 1  # 1: clip bootstrapped values at -1/(1-gamma), the least a value can be; 0: do not
    phi_loss: str = "huber"  # huber (errors beyond one step of distance pull linearly) or mse (plain expectile regression)

    # --- successor features / actor
    lr: float = 3e-4
    sf_tau: float = 0.01
    gamma: float = 0.98
    noise_std: float = 0.2
    noise_clip: float = 0.3
    actor_update_every: int = 2  # TD3's delayed actor update
    bc_alpha: float = 2.5  # TD3+BC weight of the offline actor's Q term (0 disables the behaviour-cloning pull)
    cov_refresh: int = 1000
    cov_samples: int = 10_000
    batch_size: int = 256
    train_steps: int = 10_000

    # --- RND exploration
    explore_steps: int = 30_000
    seed_steps: int = 4000
    explore_hidden_dim: int = 256
    explore_lr: float = 3e-4
    explore_batch_size: int = 256
    explore_update_every: int = 1  # gradient steps happen every this many env steps (after seed_steps)
    explore_gamma: float = 0.99
    explore_noise_std: float = 0.2
    explore_episode_steps: int = 0  # cut exploration episodes after this many steps (0 -> the env's own length)
    explore_truncate_stuck: int = 1  # 1: cut an exploration episode where the embodiment says it is stuck (an upside-down cheetah); 0: never
    rnd_hidden: int = 256
    rnd_out: int = 128
    rnd_lr: float = 1e-4
    obs_clip: float = 5.0

    # --- expert data
    expert_episodes: int = 100

    def __post_init__(self) -> None:
        check_field_types(self)
        self.validate()

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> "PriorConfig":
        """The named preset with ``overrides`` applied (unknown names raise :class:`ConfigError`)."""
        if name not in PRESETS:
            raise ConfigError(f"unknown prior preset {name!r}; choose one of {', '.join(PRESETS)}")
        return cls(preset=name, **PRESETS[name]).replace(**overrides)

    def replace(self, **overrides: Any) -> "PriorConfig":
        """These settings with ``overrides``; an unknown name, a wrong type or a value out of range is a
        :class:`ConfigError` naming the setting (the new config validates when it is made)."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise ConfigError(f"unknown prior setting(s) {', '.join(bad)}; valid settings are {', '.join(sorted(names))}")
        return dataclasses.replace(self, **overrides)

    def with_strings(self, assignments: list[str] | tuple[str, ...]) -> "PriorConfig":
        """Apply ``key=value`` strings (the CLI's ``--set``, read as every config's are:
        :func:`forge.fields.parse_assignment`); a whole number given for a float setting is stored as a float."""
        floats = {f.name for f in dataclasses.fields(self) if str(f.type) == "float"}
        overrides: dict[str, Any] = {}
        for item in assignments:
            key, value = parse_assignment(item)
            if key in floats and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            overrides[key] = value
        return self.replace(**overrides)

    def validate(self) -> None:
        if self.feature_dim < 1 or self.hidden_dim < 1 or self.batch_size < 2:
            raise ConfigError("feature_dim, hidden_dim must be >= 1 and batch_size >= 2")
        for name in ("p_future_goal", "expectile"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.geom_p < 1.0:
            raise ConfigError(f"geom_p must lie strictly between 0 and 1, got {self.geom_p}")
        if not 0.0 < self.gamma < 1.0:
            raise ConfigError(f"gamma must lie strictly between 0 and 1, got {self.gamma}")
        if self.explore_steps < 0 or self.train_steps < 0 or self.explore_episode_steps < 0:
            raise ConfigError("explore_steps, train_steps and explore_episode_steps must be >= 0")
        if self.phi_loss not in ("mse", "huber"):
            raise ConfigError(f"phi_loss must be mse or huber, got {self.phi_loss!r}")
        if self.phi_bound_targets not in (0, 1):
            raise ConfigError(f"phi_bound_targets must be 0 or 1, got {self.phi_bound_targets}")
        if self.explore_truncate_stuck not in (0, 1):
            raise ConfigError(f"explore_truncate_stuck must be 0 or 1, got {self.explore_truncate_stuck}")
        if self.device not in ("auto", "cpu") and not self.device.startswith("cuda"):
            raise ConfigError(f"device must be auto, cpu or cuda[:N], got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PriorConfig":
        """The config a prior directory recorded; settings added since it was written take the value
        that describes how it was made (:data:`BEFORE_KEYS_EXISTED`), not today's default. A key this
        FORGE does not know (and never had) is refused: the prior was made by something else."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names - RETIRED_KEYS)
        if unknown:
            raise ConfigError(f"unknown prior setting(s) {', '.join(unknown)} in a stored prior config; it was not "
                              "written by this FORGE")
        return cls(**{k: v for k, v in {**BEFORE_KEYS_EXISTED, **data}.items() if k in names})

    def resolved_device(self) -> str:
        from forge.device import resolve_device

        return resolve_device(self.device)


PRESETS: dict[str, dict[str, Any]] = {
    "cpu": dict(
        hidden_dim=256, phi_hidden_dim=256, batch_size=256, lr=3e-4, phi_lr=5e-4, sf_tau=0.01,
        explore_steps=30_000, train_steps=10_000, explore_hidden_dim=256, rnd_hidden=256, rnd_out=128,
        explore_batch_size=256, cov_samples=10_000, explore_update_every=2,
    ),
    "paper": dict(
        hidden_dim=1024, phi_hidden_dim=1024, batch_size=1024, lr=1e-4, phi_lr=5e-4, sf_tau=0.01,
        explore_steps=1_000_000, train_steps=1_000_000, explore_hidden_dim=1024, rnd_hidden=1024,
        rnd_out=512, explore_batch_size=1024, cov_samples=10_000,
    ),
}
