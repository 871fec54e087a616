"""EpisodeBuffer: storage, aliases, disk round trip with memory maps, and goal-sampling statistics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forge.prior import EpisodeBufferError, EpisodeBuffer, TorchTransitions


def make_buffer(lengths=(50, 30, 120), obs_dim=3, act_dim=2, seed=0) -> EpisodeBuffer:
    rng = np.random.default_rng(seed)
    buf = EpisodeBuffer(obs_dim, act_dim, {"joint_forces": (4,), "door_hinge": ()}, capacity=4)
    for i, t in enumerate(lengths):
        obs = rng.normal(size=(t + 1, obs_dim)).astype(np.float32)
        buf.add_episode(obs[:-1], rng.uniform(-1, 1, (t, act_dim)), obs[1:], i == 0, i != 0,
                        {"joint_forces": rng.normal(size=(t, 4)), "door_hinge": rng.uniform(0, 1.6, t)},
                        source="rnd" if i < 2 else "expert")
    return buf


def test_add_and_aliases():
    buf = make_buffer()
    assert len(buf) == 200 and buf.num_episodes == 3
    assert [e.length for e in buf.episodes()] == [50, 30, 120]
    assert buf.terminated.sum() == 1 and buf.terminated[49] and buf.truncated[79] and buf.truncated[199]
    np.testing.assert_array_equal(buf.episode_ids[:50], 0)
    inputs = buf.reward_inputs(np.array([0, 60, 199]))
    assert set(inputs) == {"observation", "action", "joint_forces", "door_hinge"}
    np.testing.assert_array_equal(inputs["observation"], buf.next_observations[[0, 60, 199]])
    np.testing.assert_array_equal(inputs["action"], buf.actions[[0, 60, 199]])
    assert inputs["joint_forces"].shape == (3, 4) and inputs["door_hinge"].shape == (3,)
    with pytest.raises(EpisodeBufferError):
        buf.reward_inputs([0], names=["qpos"])
    # observation continuity within an episode: s'_t == s_{t+1}
    np.testing.assert_array_equal(buf.next_observations[:49], buf.observations[1:50])


def test_missing_fields_are_marked():
    buf = EpisodeBuffer(2, 1, {"joint_forces": (3,)})
    buf.add_episode(np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((5, 2)), False, True)
    buf.add_episode(np.zeros((4, 2)), np.zeros((4, 1)), np.zeros((4, 2)), False, True, {"joint_forces": np.ones((4, 3))})
    mask = buf.complete_mask()
    assert mask.tolist() == [False] * 5 + [True] * 4
    assert np.isnan(buf.fields["joint_forces"][:5]).all()
    assert buf.stats()["incomplete_rows"] == {"joint_forces": 5}


def test_save_load_mmap_round_trip(tmp_path):
    buf = make_buffer()
    buf.meta["note"] = "x"
    buf.save(tmp_path / "b")
    for mmap in (True, False):
        back = EpisodeBuffer.load(tmp_path / "b", mmap=mmap)
        assert isinstance(back.observations, np.memmap) == mmap
        assert len(back) == len(buf) and back.episode_starts == buf.episode_starts
        assert back.episode_sources == buf.episode_sources and back.meta == {"note": "x"}
        for name in ("observations", "next_observations", "actions", "terminated", "truncated", "episode_ids"):
            np.testing.assert_array_equal(getattr(back, name), getattr(buf, name))
        for k, v in buf.fields.items():
            np.testing.assert_array_equal(back.fields[k], v)
    # a loaded (memory-mapped, read-only) buffer still accepts new episodes: it copies on growth
    back = EpisodeBuffer.load(tmp_path / "b")
    back.add_episode(np.ones((3, 3)), np.ones((3, 2)), np.ones((3, 3)), True, False, source="expert")
    assert len(back) == 203 and back.num_episodes == 4


def test_incomplete_directory_is_rejected(tmp_path):
    make_buffer().save(tmp_path / "b")
    (tmp_path / "b" / "buffer.json").unlink()
    with pytest.raises(EpisodeBufferError, match="no complete buffer"):
        EpisodeBuffer.load(tmp_path / "b")


def _goal_stats(goals: np.ndarray, idx: np.ndarray, buf: EpisodeBuffer) -> tuple[float, float]:
    ep = buf.episode_ids
    future = (goals > idx) & (ep[goals] == ep[idx])
    return float(future.mean()), float((goals - idx)[future].mean())


def test_goal_sampling_statistics_numpy_and_torch():
    buf = EpisodeBuffer(1, 1)
    buf.add_episode(np.zeros((5000, 1)), np.zeros((5000, 1)), np.zeros((5000, 1)), False, True)
    buf.add_episode(np.zeros((5000, 1)), np.zeros((5000, 1)), np.zeros((5000, 1)), False, True)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 4000, 200_000)  # far from the episode end, so clipping is rare
    goals = buf.sample_goals(idx, rng, p_future=0.625, geom_p=0.99)
    frac, offset = _goal_stats(goals, idx, buf)
    # a random goal lands in the same episode's future with prob. ~ 0.375 * 0.5 * (5000 - i)/5000
    random_future = 0.375 * np.mean((5000 - idx - 1) / 10000)
    assert abs(frac - (0.625 + random_future)) < 0.01
    future_only = buf.sample_goals(idx, rng, p_future=1.0, geom_p=0.99)
    assert np.all(future_only > idx) and np.all(buf.episode_ids[future_only] == buf.episode_ids[idx])
    assert abs((future_only - idx).mean() - 100.0) < 2.0  # mean of Geometric(0.01) is 100

    data = TorchTransitions.from_buffer(buf)
    gen = torch.Generator().manual_seed(0)
    t_idx = torch.as_tensor(idx)
    t_goals = data.sample_goals(t_idx, 1.0, 0.99, gen).numpy()
    assert np.all(t_goals > idx) and abs((t_goals - idx).mean() - 100.0) < 2.0
    t_mixed = data.sample_goals(t_idx, 0.625, 0.99, gen).numpy()
    assert abs(_goal_stats(t_mixed, idx, buf)[0] - frac) < 0.01


def test_goals_clip_at_episode_end():
    buf = make_buffer(lengths=(10, 10))
    rng = np.random.default_rng(0)
    idx = np.full(1000, 8)
    goals = buf.sample_goals(idx, rng, p_future=1.0, geom_p=0.5)
    assert set(np.unique(goals)) <= {9}
    last = np.full(100, 9)
    assert np.all(buf.sample_goals(last, rng, p_future=1.0) == 9)


def test_extend_and_select():
    a, b = make_buffer(seed=1), make_buffer(lengths=(7,), seed=2)
    a.extend(b)
    assert a.num_episodes == 4 and len(a) == 207
    sub = a.select_episodes([1, 3])
    assert len(sub) == 37 and sub.episode_sources == ["rnd", "rnd"]
    np.testing.assert_array_equal(sub.observations[30:], b.observations)


def test_coverage_counts_successes_per_source():
    from forge.prior import coverage

    def episode(buf, hinge_path, source, obs_dim=39, act_dim=28, field="door_hinge"):
        t = len(hinge_path)
        nxt = np.zeros((t, obs_dim), np.float32)
        nxt[:, 28] = hinge_path
        fields = {field: np.asarray(hinge_path, np.float32)} if field else {}
        buf.add_episode(np.zeros((t, obs_dim)), np.zeros((t, act_dim)), nxt, False, True, fields, source)

    door = EpisodeBuffer(39, 28, {"door_hinge": ()})
    episode(door, [0.1, 0.3, 0.45], "rnd")
    episode(door, [0.2, 1.0, 1.36], "expert")
    episode(door, [0.2, 1.2, 1.34], "expert")
    rep = coverage(door, "adroit")["sources"]
    assert rep["rnd"] == {"episodes": 1, "transitions": 3, "terminated": 0, "successes": 0,
                          "max_door_hinge": pytest.approx(0.45)}
    assert rep["expert"]["successes"] == 1 and rep["all"]["successes"] == 1
    assert rep["all"]["max_door_hinge"] == pytest.approx(1.36)

    hum = EpisodeBuffer(376, 17)
    for start, peak, fell in ((1.4, 1.4, False), (0.15, 1.3, False), (0.15, 0.9, True)):  # upright start, stood up, did not
        obs = np.zeros((3, 376), np.float32)
        obs[:, 0] = [start, peak, peak]
        hum.add_episode(obs, np.zeros((3, 17)), obs, np.array([False, False, fell]), np.array([False, False, not fell]))
    rep = coverage(hum, "humanoid")["sources"]["all"]
    assert rep["successes"] == 1 and rep["max_torso_height"] == pytest.approx(1.4)
    assert rep["terminated"] == 1  # the episode that ended by the env's own termination
