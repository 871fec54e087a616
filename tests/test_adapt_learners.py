"""The learners behind train_candidate: both run, inherit, round-trip their checkpoints and contain bad rewards.

These use an untrained prior of small size over random-action cheetah transitions: what is checked
here is plumbing and numbers that do not depend on pretraining. Learning itself is checked by the
slow tests in test_adapt_learning.py.
"""

import numpy as np
import pytest
import torch

from forge.adapt import AdaptConfig, Checkpoint, train_candidate
from forge.adapt.policy import load_policy
from forge.errors import ForgeError

FORWARD = """
import numpy as np
def compute_reward(observation, action):
    speed_temperature = 1.0
    forward = float(observation[8]) / speed_temperature
    ctrl = 0.1 * float(np.sum(np.square(action)))
    return forward - ctrl, {"forward": forward, "ctrl": -ctrl}
"""

BREAKS_LATER = """
def compute_reward(observation):
    if observation[8] > 0.5:
        raise ValueError("fast states are not handled")
    return float(observation[8]), {"v": float(observation[8])}
"""


@pytest.fixture(scope="module")
def task(cheetah):
    return cheetah


@pytest.fixture(scope="module")
def prior(tiny_prior):
    return tiny_prior


def _cfg(**kw):
    return AdaptConfig.from_preset(
        "cpu", batch_size=64, eval_episodes=1, relabel_size=1500, sac_hidden=32, sac_batch_size=32, torch_threads=1, **kw
    )


def test_forge_learner_runs_inherits_and_round_trips(task, prior, tmp_path):
    first = train_candidate(task, FORWARD, None, 400, _cfg(), prior=prior, seed=0)
    assert first.ok, first.error
    assert first.env_steps == 400 and first.checkpoint.kind == "forge-sf"
    assert first.evaluation["mean_length"] == 1000
    assert set(first.component_stats) == {"forward", "ctrl"}
    assert first.metrics["skill_fits"][0]["rows"] == 1500
    # the inherited child starts from the parent's weights, not from pi0
    child = train_candidate(task, FORWARD, first.checkpoint, 200, _cfg(), prior=prior, seed=1)
    assert child.ok, child.error

    first.checkpoint.save(tmp_path / "ck")
    loaded = Checkpoint.load(tmp_path / "ck")
    via_bytes = Checkpoint.from_bytes(first.checkpoint.to_bytes())
    obs = np.random.default_rng(0).normal(size=(5, 17)).astype(np.float32)
    a = [load_policy(c, task)(o) for c in (first.checkpoint, loaded, via_bytes) for o in obs]
    a = np.array(a).reshape(3, 5, 6)
    assert np.array_equal(a[0], a[1]) and np.array_equal(a[0], a[2])


def test_sac_from_scratch_and_inherited(task, tmp_path):
    scratch = train_candidate(task, FORWARD, None, 300, _cfg(), learner="sb3-sac", seed=0)
    assert scratch.ok, scratch.error
    assert scratch.checkpoint.kind == "sb3-sac"
    assert scratch.metrics["learning_starts"] == 60
    last = scratch.metrics["chunks"][-1]  # SB3's losses reach the metrics (and so TensorBoard)
    assert last["env_steps"] == 300 and {"actor_loss", "critic_loss", "ent_coef"} <= set(last)
    inherited = train_candidate(task, FORWARD, scratch.checkpoint, 200, _cfg(), learner="sb3-sac", seed=0)
    assert inherited.ok, inherited.error
    assert inherited.metrics["learning_starts"] == 0
    # round trip through disk gives the same deterministic actions
    scratch.checkpoint.save(tmp_path / "sac")
    obs = np.zeros(17, dtype=np.float32)
    a = load_policy(scratch.checkpoint, task)(obs)
    b = load_policy(Checkpoint.load(tmp_path / "sac"), task)(obs)
    assert np.array_equal(a, b)


def test_forge_child_refuses_a_sac_parent(task, prior):
    scratch = train_candidate(task, FORWARD, None, 100, _cfg(), learner="sb3-sac", seed=0)
    with pytest.raises(ForgeError, match="sb3-sac"):
        train_candidate(task, FORWARD, scratch.checkpoint, 100, _cfg(), prior=prior)


def test_reward_that_raises_mid_training_fails_the_candidate_only(task, prior):
    result = train_candidate(task, BREAKS_LATER, None, 300, _cfg(), prior=prior, seed=0)
    # either the trial already saw a fast state, or training hits one: both end as a failed candidate
    if result.ok:
        pytest.fail("a reward that raises on fast states should fail once such a state appears")
    assert result.fitness == 0.0 and "fast states" in result.error


def test_rejected_reward_is_a_failed_result(task, prior):
    result = train_candidate(task, "import os\ndef compute_reward(observation):\n    return 0.0, {}\n", None, 100, _cfg(), prior=prior)
    assert not result.ok and result.fitness == 0.0 and "rejected" in result.error


def test_residual_critic_lowers_td_error_on_a_nonlinear_reward(task, prior):
    """Policy evaluation (actor frozen, so both runs see identical data) of a reward that the random
    features of this prior cannot express: only the residual critic can learn it, so the TD error of
    the value the actor would follow must end lower with it than without it."""
    squared_speed = """
def compute_reward(observation):
    speed = min(abs(float(observation[8])), 2.0)
    return 0.1 * speed * speed, {"speed": speed}
"""
    errors = {}
    for residual in (True, False):
        torch.manual_seed(0)
        cfg = _cfg(residual_critic=residual, train_actor=False)
        r = train_candidate(task, squared_speed, None, 3000, cfg, prior=prior, seed=0)
        assert r.ok, r.error
        errors[residual] = r.metrics["curve"][-1]["q_td_error"]
    assert errors[True] < 0.8 * errors[False]


def test_checkpoint_of_live_tensors_holds_detached_host_copies():
    import torch

    weight = torch.nn.Parameter(torch.ones(3))
    ckpt = Checkpoint.of("forge-sf", {"w": weight}, {"task": "t"})
    with torch.no_grad():
        weight.add_(1.0)  # training goes on after the checkpoint was taken
    assert torch.equal(ckpt.tensors["w"], torch.ones(3))
    assert ckpt.tensors["w"].device.type == "cpu" and not ckpt.tensors["w"].requires_grad
    assert ckpt.meta == {"task": "t"}
