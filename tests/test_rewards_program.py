"""Well-formed rewards in varied styles: accepted, and equal batched and per row."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from forge.rewards import RewardConfig, RewardError, RewardProgram, sample_reward_inputs
from forge.tasks import get_task

CHEETAH = get_task("cheetah-run")

# (id, source, expected relabel mode or None when any mode is fine)
GOOD = [
    (
        "scalar-branches-math",
        """
import math

def compute_reward(obs, action):
    v = obs[8]
    forward = 1.5 * v if v > 0 else 3.0 * v
    effort = 0.0
    for a in action:
        effort += a * a
    upright = math.cos(obs[1])
    return forward - 0.05 * effort + 0.1 * upright, {"forward": forward, "effort": effort, "upright": upright}
""",
        "per-row",
    ),
    (
        "vectorised-ellipsis",
        """
import numpy as np

def compute_reward(observation, action):
    speed = observation[..., 8]
    ctrl = 0.1 * np.sum(np.square(action), axis=-1)
    return speed - ctrl, {"speed": speed, "ctrl": ctrl}
""",
        "batched-leading",
    ),
    (
        "per-step-style-elementwise",
        """
def compute_reward(obs, action):
    speed = obs[8]
    height = obs[0]
    ctrl = 0.1 * (action[0] ** 2 + action[1] ** 2 + action[2] ** 2)
    return speed - ctrl + 0.5 * np.tanh(height), {"speed": speed, "ctrl": ctrl}
""",
        "batched-trailing",
    ),
    (
        "numpy-reductions-per-row",
        """
import numpy as np
def compute_reward(obs, action):
    ctrl = np.sum(action ** 2)
    joints = np.linalg.norm(obs[11:17])
    return float(obs[8] - 0.1 * ctrl - 0.01 * joints), {"ctrl": float(ctrl), "joints": float(joints)}
""",
        "per-row",
    ),
    (
        "helpers-constants-annotations",
        '''
"""Run fast, stay level."""
SPEED_WEIGHT = 1.0
TILT_SCALE: float = 0.5

def _tilt_penalty(angle: float) -> float:
    return TILT_SCALE * angle * angle

def compute_reward(obs: np.ndarray, action: np.ndarray) -> Tuple[float, Dict[str, float]]:
    """Forward speed minus a tilt penalty."""
    tilt = _tilt_penalty(obs[1])
    print("debug", tilt)
    return SPEED_WEIGHT * obs[8] - tilt, {"speed": obs[8], "tilt": tilt}
''',
        None,
    ),
    (
        "from-imports-and-aliases",
        """
from numpy import clip, tanh
import numpy as jnp
import math as m
from typing import Dict, Tuple
from numpy.linalg import norm

def compute_reward(obs, action) -> Tuple[float, Dict[str, float]]:
    speed = clip(obs[8], -5.0, 5.0)
    smooth = tanh(norm(action))
    return float(speed - 0.1 * smooth + 0.0 * m.pi + 0.0 * jnp.e), {"speed": float(speed), "smooth": float(smooth)}
""",
        None,
    ),
    (
        "obs-only-and-numpy-scalars",
        """
def compute_reward(observation):
    v = np.float32(observation[8])
    return v, {"speed": np.asarray(v), "moving": bool(abs(v) > 0.1), "one": 1}
""",
        None,
    ),
    (
        "action-only",
        """
def compute_reward(action):
    return -float(sum(a * a for a in action)), {}
""",
        "per-row",
    ),
    (
        "conditional-components",
        """
def compute_reward(obs):
    comps = {"speed": float(obs[8])}
    if obs[8] > 0.0:
        comps["bonus"] = 1.0
    return comps["speed"] + comps.get("bonus", 0.0), comps
""",
        "per-row",
    ),
    (
        "try-except-and-comprehension",
        """
def compute_reward(obs, action):
    try:
        ratio = float(obs[8]) / float(abs(obs[9]) + 1e-3)
    except ZeroDivisionError:
        ratio = 0.0
    big = max([abs(float(a)) for a in action])
    return min(ratio, 10.0) - big, {"ratio": ratio, "big": big}
""",
        "per-row",
    ),
    (
        "where-and-match",
        """
def compute_reward(obs, action):
    speed = obs[..., 8]
    fast = np.where(speed > 1.0, 1.0, 0.0)
    match 2:
        case 2:
            scale = 2.0
        case _:
            scale = 1.0
    return scale * speed + fast, {"fast": fast}
""",
        "batched-leading",
    ),
    (
        "none-components",
        """
def compute_reward(obs):
    return float(obs[8]), None
""",
        None,
    ),
]


@pytest.fixture(scope="module")
def samples():
    return sample_reward_inputs(CHEETAH, 32, seed=0)


@pytest.fixture(scope="module")
def batch():
    return sample_reward_inputs(CHEETAH, 300, seed=7)


def _per_row(prog: RewardProgram, batch) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    n = len(batch["observation"])
    outs = [prog({k: v[i] for k, v in batch.items()}) for i in range(n)]
    rewards = np.array([r for r, _ in outs])
    names = prog.component_names
    return rewards, {k: np.array([c[k] for _, c in outs]) for k in names}


@pytest.mark.parametrize("name,source,mode", GOOD, ids=[g[0] for g in GOOD])
def test_good_program_batched_equals_per_row(name, source, mode, samples, batch):
    prog = RewardProgram.from_source(source, CHEETAH, sample_inputs=samples)
    rewards, comps = prog.relabel(batch)
    assert rewards.dtype == np.float32 and rewards.shape == (300,)
    assert all(v.dtype == np.float32 and v.shape == (300,) for v in comps.values())
    if mode is not None:
        assert prog.last_relabel_mode == mode
    ref_r, ref_c = _per_row(prog, batch)
    np.testing.assert_allclose(rewards, ref_r, rtol=1e-4, atol=1e-5)
    assert set(comps) == set(ref_c)
    for k in comps:
        np.testing.assert_allclose(comps[k], ref_c[k], rtol=1e-4, atol=1e-5)
    assert np.isfinite(rewards).all()
    assert prog.nonfinite_count == 0


def test_known_values(samples):
    prog = RewardProgram.from_source(GOOD[1][1], CHEETAH, sample_inputs=samples)
    obs, act = samples["observation"], samples["action"]
    expected = obs[:, 8] - 0.1 * np.sum(act**2, axis=1)
    rewards, comps = prog.relabel(samples)
    np.testing.assert_allclose(rewards, expected, rtol=1e-5)
    np.testing.assert_allclose(comps["ctrl"], 0.1 * np.sum(act**2, axis=1), rtol=1e-5)
    np.testing.assert_allclose(prog.trial.rewards, expected, rtol=1e-5)
    assert prog.component_names == ("speed", "ctrl") and prog.arg_names == ("observation", "action")
    r, c = prog({"observation": obs[0], "action": act[0], "unused": 1.0})
    assert isinstance(r, float) and set(c) == {"speed", "ctrl"}
    assert r == pytest.approx(float(expected[0]), rel=1e-5)


def test_raw_llm_reply_is_accepted(samples):
    reply = "Here you go:\n\n```python\n" + GOOD[0][1].strip() + "\n```\n\nThis favours forward motion."
    prog = RewardProgram.from_source(reply, CHEETAH, sample_inputs=samples)
    assert prog.source.startswith("import math")
    assert prog.component_names == ("forward", "effort", "upright")


def test_conditional_components_fill_zero(samples, batch):
    prog = RewardProgram.from_source(GOOD[8][1], CHEETAH, sample_inputs=samples)
    _, comps = prog.relabel(batch)
    bonus = comps["bonus"]
    np.testing.assert_array_equal(bonus, (batch["observation"][:, 8] > 0).astype(np.float32))


def test_input_arrays_are_not_modified(samples):
    src = "def compute_reward(obs):\n    x = obs.copy()\n    x[0] = 5.0\n    return float(x[0] + obs[8]), {}\n"
    prog = RewardProgram.from_source(src, CHEETAH, sample_inputs=samples)
    batch = {"observation": np.array(samples["observation"]), "action": np.array(samples["action"])}
    before = batch["observation"].copy()
    prog.relabel(batch)
    np.testing.assert_array_equal(batch["observation"], before)
    assert batch["observation"].flags.writeable  # the caller's array keeps its own flags


def test_parallel_per_row_matches_serial(samples, batch):
    config = RewardConfig(parallel_rows=100, parallel_min_s=0.0, workers=2)
    prog = RewardProgram.from_source(GOOD[0][1], CHEETAH, sample_inputs=samples, config=config)
    rewards, comps = prog.relabel(batch)
    assert prog.last_relabel_mode == "per-row-parallel"
    serial = prog.with_config(parallel_rows=10**9)
    r2, c2 = serial.relabel(batch)
    assert serial.last_relabel_mode == "per-row"
    np.testing.assert_array_equal(rewards, r2)
    for k in c2:
        np.testing.assert_array_equal(comps[k], c2[k])


def test_parallel_runtime_error_reports_batch_row(samples, batch):
    src = "def compute_reward(obs):\n    if obs[8] > 1e6:\n        raise ValueError('boom')\n    return float(obs[8]), {}\n"
    config = RewardConfig(parallel_rows=100, parallel_min_s=0.0, workers=2)
    prog = RewardProgram.from_source(src, CHEETAH, sample_inputs=samples, config=config)
    bad = {k: np.array(v) for k, v in batch.items()}
    bad["observation"][250, 8] = 1e7
    with pytest.raises(RewardError) as info:
        prog.relabel(bad)
    assert info.value.stage == "runtime" and "row 250" in str(info.value) and "boom" in info.value.details


def test_trial_can_be_skipped():
    prog = RewardProgram.from_source(GOOD[1][1], CHEETAH, trial=False)
    assert prog.trial is None and prog.component_names == ()
    prog({"observation": np.zeros(17, np.float32), "action": np.zeros(6, np.float32)})
    assert prog.component_names == ("speed", "ctrl")


def test_program_pickles_by_source(samples):
    prog = RewardProgram.from_source(GOOD[0][1], CHEETAH, sample_inputs=samples)
    clone = pickle.loads(pickle.dumps(prog))
    r1, _ = prog.relabel(samples)
    r2, _ = clone.relabel(samples)
    np.testing.assert_array_equal(r1, r2)
    assert clone.component_names == prog.component_names


def test_batch_errors_name_the_fix(samples):
    prog = RewardProgram.from_source(GOOD[1][1], CHEETAH, sample_inputs=samples)
    with pytest.raises(KeyError, match="action"):
        prog.relabel({"observation": samples["observation"]})
    with pytest.raises(ValueError, match="expected"):
        prog.relabel({"observation": samples["observation"][:, :5], "action": samples["action"]})
    rewards, comps = prog.relabel({k: v[:0] for k, v in samples.items()})
    assert rewards.shape == (0,) and set(comps) == {"speed", "ctrl"}


def test_sampled_states_are_real_and_cached():
    a = sample_reward_inputs(CHEETAH, 16, seed=3)
    b = sample_reward_inputs(CHEETAH, 16, seed=3)
    assert a["observation"] is b["observation"]  # cached, shared read-only
    assert a["observation"].shape == (16, 17) and a["action"].shape == (16, 6)
    assert not a["observation"].flags.writeable
    assert np.all(np.abs(a["action"]) <= 1.0) and np.std(a["observation"][:, 8]) > 0
    c = sample_reward_inputs(CHEETAH, 16, seed=4)
    assert not np.array_equal(a["observation"], c["observation"])


def test_humanoid_scalar_reward():
    task = get_task("humanoid-locomotion")
    states = sample_reward_inputs(task, 16, seed=0)
    assert states["observation"].shape == (16, 376)
    src = """
import math
def compute_reward(observation):
    z = observation[0]
    vx = observation[22]
    healthy = 5.0 if 1.0 < z < 2.0 else 0.0
    qx, qy = observation[2], observation[3]
    upright = 1.0 - 2.0 * (qx * qx + qy * qy)
    return 1.25 * vx + healthy + math.exp(-abs(observation[23])) * upright, {"healthy": healthy, "vx": vx}
"""
    prog = RewardProgram.from_source(src, task, sample_inputs=states)
    batch = {"observation": np.tile(states["observation"], (4, 1))}
    rewards, comps = prog.relabel(batch)
    assert prog.last_relabel_mode == "per-row"
    z = batch["observation"][:, 0]
    np.testing.assert_array_equal(comps["healthy"], np.where((z > 1) & (z < 2), 5.0, 0.0))
    np.testing.assert_allclose(rewards[:16], prog.trial.rewards, rtol=1e-5)


def test_config_is_checked():
    with pytest.raises(ValueError):
        RewardConfig(nonfinite="ignore")
    with pytest.raises(ValueError):
        RewardConfig(timeout_s=0)


@pytest.mark.slow
def test_relabel_100k_humanoid_scalar_reward_under_5s():
    import time

    task = get_task("humanoid-locomotion")
    states = sample_reward_inputs(task, 500, seed=0)["observation"]
    batch = {"observation": np.ascontiguousarray(np.tile(states, (200, 1)))}
    src = """
import math
def compute_reward(observation):
    z = observation[0]
    vx = observation[22]
    forward = 1.25 * vx if vx > 0 else 2.0 * vx
    healthy = 5.0 if 1.0 <= z <= 2.0 else 0.0
    ctrl = 0.0
    for f in observation[269:292]:
        ctrl += f * f
    return forward + healthy - 1e-3 * ctrl + math.exp(-abs(observation[23])), {"forward": forward, "ctrl": ctrl}
"""
    prog = RewardProgram.from_source(src, task)
    start = time.perf_counter()
    rewards, comps = prog.relabel(batch)
    elapsed = time.perf_counter() - start
    assert prog.last_relabel_mode in ("per-row", "per-row-parallel")
    assert rewards.shape == (100_000,) and elapsed < 5.0, elapsed
    np.testing.assert_allclose(rewards[:500], rewards[500:1000])


def test_adroit_named_inputs():
    task = get_task("adroit-door")
    states = sample_reward_inputs(task, 16, seed=0)
    src = """
def compute_reward(door_pos, palm_handle_delta, action):
    reach = -np.linalg.norm(palm_handle_delta, axis=-1)
    effort = 0.01 * np.sum(action ** 2, axis=-1)
    return reach + 2.0 * door_pos - effort, {"reach": reach, "effort": effort}
"""
    prog = RewardProgram.from_source(src, task, sample_inputs=states)
    assert prog.input_keys == ("door_pos", "palm_handle_delta", "action")
    rewards, comps = prog.relabel(states)
    assert prog.last_relabel_mode == "batched-leading"
    expected = -np.linalg.norm(states["palm_handle_delta"], axis=1) + 2.0 * states["door_pos"]
    expected -= 0.01 * np.sum(states["action"] ** 2, axis=1)
    np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
    r, _ = prog({k: v[3] for k, v in states.items()})
    assert r == pytest.approx(float(expected[3]), rel=1e-5)


def test_trials_from_several_threads(samples):
    import sys
    from concurrent.futures import ThreadPoolExecutor

    main = sys.modules["__main__"]
    sources = [f"def compute_reward(obs):\n    return float(obs[8]) * {k}.0, {{'k': {k}.0}}\n" for k in range(6)]
    with ThreadPoolExecutor(4) as pool:
        progs = list(pool.map(lambda s: RewardProgram.from_source(s, CHEETAH, sample_inputs=samples), sources))
    assert sys.modules["__main__"] is main
    for k, prog in enumerate(progs):
        assert prog.trial.components["k"][0] == float(k)


def test_batched_call_that_disagrees_falls_back_to_per_row(samples, batch):
    # len(obs) is 17 per row but the batch size in the leading layout: shapes fit, values do not
    src = "def compute_reward(obs):\n    return obs[..., 8] * len(obs), {'n': 0.0 * obs[..., 8] + len(obs)}\n"
    prog = RewardProgram.from_source(src, CHEETAH, sample_inputs=samples)
    rewards, comps = prog.relabel(batch)
    assert prog.last_relabel_mode == "per-row" and prog.vectorised is False
    np.testing.assert_allclose(rewards, batch["observation"][:, 8] * 17, rtol=1e-5)
    np.testing.assert_array_equal(comps["n"], np.full(300, 17.0, np.float32))


def test_reward_error_survives_pickling():
    err = RewardError("boom", stage="runtime", lineno=3, snippet="x = 1 / 0", details="Traceback ...")
    clone = pickle.loads(pickle.dumps(err))
    assert str(clone) == str(err) == "line 3: `x = 1 / 0` — boom"
    assert (clone.stage, clone.lineno, clone.details) == ("runtime", 3, "Traceback ...")
    with pytest.raises(ValueError):
        RewardError("x", stage="nowhere")
