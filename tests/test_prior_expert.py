"""Expert data through the real Minari reader (datasets built locally) and .npz, with field replay."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from forge.prior import ExpertDataError, collect_episodes, load_expert
from forge.prior.expert import load_npz


@pytest.fixture()
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def _minari_dataset(dataset_id: str, episodes: list[dict], env: gym.Env) -> None:
    import minari
    from minari.data_collector import EpisodeBuffer as MinariEpisode

    bufs = [MinariEpisode(id=i, seed=e.get("seed"), observations=e["obs"], actions=e["act"], rewards=np.zeros(len(e["act"])),
                          terminations=np.zeros(len(e["act"]), bool), truncations=np.r_[np.zeros(len(e["act"]) - 1, bool), True],
                          infos=e.get("infos")) for i, e in enumerate(episodes)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(dataset_id, bufs, env=env, algorithm_name="random")


def _rollout(env: gym.Env, seed: int, steps: int, with_state: bool = False) -> dict:
    rng = np.random.default_rng(seed)
    o, _ = env.reset(seed=seed)
    obs, acts, qvel, states = [o], [], [], []
    base = env.unwrapped
    if with_state:
        states.append(base.get_env_state())
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        o, *_ = env.step(a)
        obs.append(o), acts.append(a), qvel.append(np.array(base.data.qvel, np.float32))
        if with_state:
            states.append(base.get_env_state())
    out = {"obs": np.stack(obs).astype(np.float32), "act": np.stack(acts), "qvel": np.stack(qvel), "seed": seed}
    if with_state:
        out["infos"] = {"state": {k: np.stack([s[k] for s in states]) for k in states[0]}}
    return out


def test_minari_cheetah_by_id(minari_root):
    env = gym.make("HalfCheetah-v5", max_episode_steps=25)
    eps = [_rollout(env, 3 + i, 25) for i in range(3)]
    _minari_dataset("forgetest/cheetah/tiny-v0", eps, env)
    buf = load_expert("forgetest/cheetah/tiny-v0", "cheetah", episodes=2)
    assert buf.num_episodes == 2 and len(buf) == 50 and set(buf.episode_sources) == {"expert"}
    np.testing.assert_allclose(buf.observations[:25], eps[0]["obs"][:-1])
    np.testing.assert_allclose(buf.next_observations[:25], eps[0]["obs"][1:])
    np.testing.assert_allclose(buf.fields["action"][25:], eps[1]["act"])
    assert buf.truncated[24] and not buf.terminated.any()


def test_minari_missing_dataset_names_the_fix(minari_root):
    with pytest.raises(ExpertDataError, match="minari download"):
        load_expert("D4RL/door/expert-v2", "adroit", episodes=1)


def test_adroit_fields_replayed_from_state_and_seed(minari_root, tmp_path):
    from forge.tasks.builtin import make_adroit_door_env

    env = make_adroit_door_env()
    with_state = _rollout(env, 11, 12, with_state=True)
    with_state["seed"] = None  # only the per-step state can recover the fields
    seed_only = _rollout(env, 12, 12)
    _minari_dataset("forgetest/door/tiny-v0", [with_state, seed_only], env)
    buf = load_expert("forgetest/door/tiny-v0", "adroit")
    assert buf.meta["expert"]["field_sources"] == {"infos-state": 1, "seed-replay": 1}
    assert buf.complete_mask().all()
    np.testing.assert_allclose(buf.fields["joint_velocities"][:12], with_state["qvel"], atol=1e-5)
    np.testing.assert_allclose(buf.fields["joint_velocities"][12:], seed_only["qvel"], atol=1e-5)
    np.testing.assert_allclose(buf.fields["door_hinge"], buf.next_observations[:, 28], atol=1e-6)

    # the same episode as a bare .npz: no seed, no state -> observation-derived fields, the rest NaN
    path = tmp_path / "bare.npz"
    np.savez(path, observations=seed_only["obs"][:-1], next_observations=seed_only["obs"][1:], actions=seed_only["act"],
             episode_lengths=np.array([12]))
    bare = load_expert(str(path), "adroit")
    assert bare.meta["expert"]["field_sources"] == {"observation": 1}
    assert not bare.complete_mask().any()
    assert bare.complete_mask(["hand_qpos", "door_hinge", "palm_handle_delta"]).all()
    assert np.isnan(bare.fields["joint_velocities"]).all()
    np.testing.assert_allclose(bare.fields["hand_qpos"], seed_only["obs"][1:, :27], atol=1e-6)
    env.close()


def test_collect_episodes_npz_round_trip(tmp_path):
    from forge.tasks import get_task

    task = get_task("cheetah-run")
    rng = np.random.default_rng(0)
    path = collect_episodes(task, lambda obs: rng.uniform(-1, 1, 6).astype(np.float32), episodes=2, seed=5, out=tmp_path / "demo")
    assert path.suffix == ".npz" and path.is_file()
    eps = load_npz(path)
    assert len(eps) == 2 and len(eps[0].actions) == 1000
    buf = load_expert(str(path), "cheetah", episodes=1)
    assert len(buf) == 1000 and buf.truncated[-1]
    env = task.make_env()
    first, _ = env.reset(seed=5)
    np.testing.assert_allclose(buf.observations[0], first, atol=1e-6)


def test_wrong_embodiment_is_a_clear_error(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, observations=np.zeros((4, 5)), actions=np.zeros((4, 6)), terminated=np.r_[0, 0, 0, 1])
    with pytest.raises(ExpertDataError, match="embodiment 'cheetah' has 17/6"):
        load_expert(str(path), "cheetah")
    with pytest.raises(ExpertDataError, match="does not exist"):
        load_expert(str(tmp_path / "nope.npz"), "cheetah")
