"""Type checks for the scalar fields of FORGE's frozen setting dataclasses.

Settings arrive as YAML scalars from ``--set`` and config files, so ``--set seed=1.5`` is a float and
``--set adapt.batch_size=abc`` a string. Without a check the first is stored as 1.5 and run as 1, and
the second fails later with "'<' not supported between instances of 'str' and 'int'". Each config
calls :func:`check_field_types` first in its ``__post_init__``, so a wrong type is one sentence that
names the setting, before its value checks run.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

from forge.errors import ConfigError

_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
"""Exponent notation without a dot (``1e-4``), which YAML 1.1 (PyYAML) reads as a string."""


def scalar(value: Any) -> Any:
    """``value`` with a string in exponent notation turned into the float it spells (``"1e-4"`` ->
    0.0001): what YAML leaves a string, a user means as a number."""
    if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        return float(value)
    return value


def parse_assignment(item: str) -> tuple[str, Any]:
    """One ``key=value`` item of ``--set``: the value read as a YAML scalar (``3``, ``0.5``, ``1e-4``,
    ``true``, ``[a, b]``), a string when it is none of those. The one parser of every config's ``--set``."""
    import yaml

    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    key, raw = (s.strip() for s in item.split("=", 1))
    if not key:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    try:
        value = yaml.safe_load(raw) if raw else ""
    except yaml.YAMLError:
        value = raw
    return key, scalar(value)

_WORDS = {"int": "a whole number", "float": "a number", "str": "a string", "bool": "true or false"}


def _fits(kind: str, value: Any) -> bool:
    if kind == "bool":
        return isinstance(value, bool)
    if isinstance(value, bool):  # YAML's true is no number
        return False
    if kind == "int":
        return isinstance(value, int)
    if kind == "float":
        return isinstance(value, (int, float))
    return isinstance(value, str)


def check_field_types(obj: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming ``prefix + field`` for the first scalar field (annotated
    ``int``, ``float``, ``str`` or ``bool``, optionally ``| None``) whose value is of another type.
    Fields of other types (mappings, tuples, nested configs) are left to their owner."""
    for f in dataclasses.fields(obj):
        kinds = [k.strip() for k in str(f.type).split("|")]
        value = getattr(obj, f.name)
        if value is None and "None" in kinds:
            continue
        scalar = [k for k in kinds if k != "None"]
        if len(scalar) != 1 or scalar[0] not in _WORDS:
            continue
        if not _fits(scalar[0], value):
            raise ConfigError(f"setting {prefix}{f.name} must be {_WORDS[scalar[0]]}, got {value!r}")


def require(condition: bool, setting: str, rule: str, value: Any) -> None:
    """One value check: ``ConfigError("setting S must R, got V")`` unless ``condition``."""
    if not condition:
        raise ConfigError(f"setting {setting} must {rule}, got {value!r}")
