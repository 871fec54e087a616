"""Static validation: what is allowed, what is refused, and the sandbox behind it."""

from __future__ import annotations

import pytest

from forge.rewards import RewardError, validate_source
from forge.rewards.sandbox import compile_program
from forge.tasks import get_task

CHEETAH = get_task("cheetah-run")
DOOR = get_task("adroit-door")


def test_argument_names_any_subset_any_order():
    assert validate_source("def compute_reward(action, obs):\n    return 0.0, {}\n", CHEETAH) == ("action", "obs")
    assert validate_source("def compute_reward(observation):\n    return 0.0, {}\n", CHEETAH) == ("observation",)
    src = "def compute_reward(door_pos, palm_handle_delta, latch_pos):\n    return 0.0, {}\n"
    assert validate_source(src, DOOR) == ("door_pos", "palm_handle_delta", "latch_pos")


def test_obs_alias_only_for_observation_tasks():
    with pytest.raises(RewardError, match="not a reward input of adroit-door"):
        validate_source("def compute_reward(obs):\n    return 0.0, {}\n", DOOR)


@pytest.mark.parametrize(
    "body",
    [
        "x = np.add.reduce(obs)",
        "x = np.linalg.norm(obs)",
        "x = numpy.clip(obs, -1, 1).mean()",
        "x = math.fsum([1.0, 2.0])",
        "x = [v for v in obs if v > 0]",
        "x = {k: v for k, v in zip('ab', obs)}",
        "x = (lambda a: a * 2)(obs[0])",
        "x = f'{obs[0]:.2f}'",
        "x = obs.reshape(-1).astype(np.float64)[::2]",
        "with np.errstate(divide='ignore'):\n        x = obs / 0.0",
        "assert obs.shape[0] == 17, 'bad shape'",
        "x = isinstance(obs, np.ndarray)",
    ],
)
def test_allowed_constructs(body):
    src = f"def compute_reward(obs):\n    {body}\n    return 0.0, {{}}\n"
    assert validate_source(src, CHEETAH) == ("obs",)


@pytest.mark.parametrize(
    "head",
    [
        "import numpy.linalg as la\nx = la.norm",
        "from numpy import linalg\ny = linalg.det",
        "from numpy.linalg import norm",
        "from typing import Dict, Tuple",
        "import typing as t\nT = t.Dict",
        "from math import sqrt as root",
    ],
)
def test_allowed_imports(head):
    """Each import is accepted (no RewardError) and the program's signature is still read."""
    src = head + "\ndef compute_reward(obs):\n    return 0.0, {}\n"
    assert validate_source(src, CHEETAH) == ("obs",)


@pytest.mark.parametrize(
    "head,words",
    [
        ("import numpy.random", "may not be imported"),
        ("from numpy import *", "import *"),
        ("from . import x", "only numpy"),
        ("from typing import get_type_hints", "typing.get_type_hints"),
        ("import numpy.linalg as la\nx = la.tensorsolve", "not on the list"),
        ("x = np.linalg", "can only be used as"),
        ("x = np.float32.tofile", "writing arrays"),
    ],
)
def test_refused_imports_and_attributes(head, words):
    src = head + "\ndef compute_reward(obs):\n    return 0.0, {}\n"
    with pytest.raises(RewardError) as info:
        validate_source(src, CHEETAH)
    assert words in str(info.value) and info.value.stage == "validate"


def test_last_definition_wins_and_nested_returns_ignored():
    src = (
        "def compute_reward(obs):\n    return 0.0, {}\n"
        "def compute_reward(action):\n    def inner():\n        return 1.0\n    return 0.0, {}\n"
    )
    assert validate_source(src, CHEETAH) == ("action",)


def test_sandbox_has_no_dangerous_builtins_even_without_the_validator():
    prog = compile_program("def compute_reward(obs):\n    return open('/tmp/x', 'w'), {}\n")
    with pytest.raises(NameError):
        prog.fn(None)
    prog = compile_program("def compute_reward(obs):\n    import os\n    return 0.0, {}\n")
    with pytest.raises(ImportError):
        prog.fn(None)


def test_classes_cannot_be_built_in_the_sandbox():
    with pytest.raises(RewardError) as info:
        compile_program("class A:\n    pass\ndef compute_reward(obs):\n    return 0.0, {}\n")
    assert "__build_class__" in str(info.value) or "NameError" in str(info.value)
