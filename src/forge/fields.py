"""Type checks for the scalar fields of FORGE's frozen setting dataclasses.

Settings arrive as YAML scalars from ``--set`` and config files, so ``--set seed=1.5`` is a float and
``--set adapt.batch_size=abc`` a string. Without a check the first is stored as 1.5 and run as 1, and
the second fails later with "'<' not supported between instances of 'str' and 'int'". Each config
calls :func:`check_field_types` first in its ``__post_init__``, so a wrong type is one sentence that
names the setting, before its value checks run.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from forge.errors import ConfigError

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
