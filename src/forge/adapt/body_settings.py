"""Fine-tuning settings that travel with a skill prior: the body's own choice of adapt settings.

One fine-tuning setting does not serve every body (benchmarks/RESULTS.md, "One prior per body"): on the
cheetah pi0 stands still and must be left, on Ant pi0 already walks and the body's reward pulls the
actor away from walking unless z* is kept and the actor anchored to pi0. So a prior may carry the
settings chosen for its body, in ``PRIOR/finetune_settings.json``, written by ``forge calibrate``
(:mod:`forge.studies.calibration`) or by hand::

    {"preset": "cpu", "settings": {"refit_every": 1000000, "actor_anchor": 4.0}, "calibration": {...}}

Every run configured through :func:`forge.evolution.build_run_config` with that prior and that preset
starts from them; anything the user sets (config file, ``--set adapt.KEY=...``) still wins, and the
run's ``config.json`` records the final values and which of them came from the prior
(``adapt_from_prior``). A prior without the file fine-tunes with the preset as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, MutableMapping

from forge.errors import ConfigError
from forge.io import atomic_write_json, read_json

SETTINGS_FILE = "finetune_settings.json"


@dataclass(frozen=True)
class BodySettings:
    """A prior's fine-tuning settings: overrides of one adapt preset, and how they were chosen."""

    preset: str
    settings: Mapping[str, Any]
    calibration: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"preset": self.preset, "settings": dict(self.settings), "calibration": dict(self.calibration)}


def settings_line(body: BodySettings | None) -> str:
    """One line on the fine-tuning settings a prior carries (what ``forge coverage`` prints)."""
    if body is None:
        return f"fine-tuning settings: the adapt preset's (no {SETTINGS_FILE}; forge calibrate chooses some)"
    items = ", ".join(f"{k}={v}" for k, v in sorted(body.settings.items())) or "none"
    chosen = body.calibration.get("task")
    rule = body.calibration.get("rule", "mean")  # files written before the rule was recorded chose by the mean
    how = (f", chosen by forge calibrate on {chosen} from {len(body.calibration.get('candidates', []))} candidates "
           f"by the {rule} rule" if chosen else "")
    return f"fine-tuning settings: {items} over the {body.preset} preset ({SETTINGS_FILE}{how})"


def settings_path(prior_dir: str | Path) -> Path:
    return Path(prior_dir) / SETTINGS_FILE


def validate_settings(preset: str, settings: Mapping[str, Any], where: str) -> None:
    """Refuse settings that ``AdaptConfig`` would refuse, naming ``where`` they came from."""
    from forge.adapt.config import AdaptConfig

    try:
        AdaptConfig.from_preset(preset, **dict(settings))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{where}: invalid adapt settings {sorted(settings)}: {exc}") from None


def read_body_settings(prior_dir: str | Path) -> BodySettings | None:
    """The prior's settings file, checked; None when the prior has none.

    A file that is not JSON, not the expected mapping, or holds settings ``AdaptConfig`` refuses is a
    :class:`ConfigError` naming the file, so a hand edit gone wrong stops a run before it trains."""
    path = settings_path(prior_dir)
    if not path.is_file():
        return None
    try:
        data = read_json(path)
    except (ValueError, OSError) as exc:
        raise ConfigError(f"{path} is not readable JSON ({exc}); fix it or delete it to fine-tune with the preset") from None
    if not isinstance(data, dict) or not isinstance(data.get("settings"), dict):
        raise ConfigError(f"{path} must hold a mapping with a 'settings' mapping of adapt settings, "
                          f'e.g. {{"preset": "cpu", "settings": {{"actor_anchor": 4.0}}}}')
    preset = data.get("preset", "cpu")
    if not isinstance(preset, str):
        raise ConfigError(f"{path}: 'preset' must name an adapt preset, got {preset!r}")
    calibration = data.get("calibration") or {}
    if not isinstance(calibration, dict):
        raise ConfigError(f"{path}: 'calibration' must be a mapping, got {type(calibration).__name__}")
    validate_settings(preset, data["settings"], str(path))
    return BodySettings(preset=preset, settings=dict(data["settings"]), calibration=calibration)


def write_body_settings(prior_dir: str | Path, settings: BodySettings) -> Path:
    """Write (atomically) the settings file of a prior directory that holds a finished prior."""
    from forge.prior.artifact import MANIFEST

    prior_dir = Path(prior_dir)
    if not (prior_dir / MANIFEST).is_file():
        raise ConfigError(f"{prior_dir} holds no finished skill prior (no {MANIFEST}); pass the directory forge pretrain wrote")
    validate_settings(settings.preset, settings.settings, f"settings for {prior_dir}")
    return atomic_write_json(settings_path(prior_dir), settings.to_dict())


def apply_body_settings(tree: MutableMapping[str, Any]) -> list[str]:
    """Fill a run's settings tree with its prior's fine-tuning settings where the tree sets none.

    Applies only when the run fine-tunes with the preset the settings were chosen for (``adapt_preset``,
    ``cpu`` by default) and only to keys the tree's ``adapt`` mapping does not set, so the user's own
    settings win. Returns the names filled in (what the run records as ``adapt_from_prior``)."""
    prior = tree.get("prior")
    if not prior:
        return []
    body = read_body_settings(prior)
    if body is None or body.preset != str(tree.get("adapt_preset", "cpu")):
        return []
    adapt = tree.get("adapt")
    if adapt is not None and not isinstance(adapt, MutableMapping):
        return []  # a typed AdaptConfig given in full: nothing is left to fill
    adapt = dict(adapt or {})
    filled = sorted(k for k in body.settings if k not in adapt)
    for key in filled:
        adapt[key] = body.settings[key]
    if filled:
        tree["adapt"] = adapt
    return filled
