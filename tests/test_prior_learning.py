"""Does the prior *learn*? Checked on a deterministic 1-D line where the right answers are known.

The line: state x in [-1, 1], action a in [-1, 1], x' = clip(x + 0.1 a, -1, 1). The fewest steps
between x and g are ceil(|x - g| / 0.1), so temporal distance is known exactly, and rollouts are a
one-line tensor function, so Monte-Carlo returns are cheap.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """Two cores are shared by several developers; one thread per test avoids oversubscription."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
from scipy.stats import spearmanr

from forge.prior import HILP, RND, EpisodeBuffer, SFAgent, TorchTransitions

STEP = 0.1


def line_step(x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    return (x + STEP * a).clamp(-1.0, 1.0)


def random_walk_buffer(episodes: int = 40, length: int = 100, seed: int = 0) -> EpisodeBuffer:
    rng = np.random.default_rng(seed)
    buf = EpisodeBuffer(1, 1, {})
    for _ in range(episodes):
        x = rng.uniform(-1, 1)
        acts = rng.uniform(-1, 1, (length, 1)).astype(np.float32)
        xs = [x]
        for a in acts[:, 0]:
            xs.append(float(np.clip(xs[-1] + STEP * a, -1, 1)))
        xs = np.asarray(xs, np.float32)[:, None]
        buf.add_episode(xs[:-1], acts, xs[1:], False, True)
    return buf


def _hilp_spearman(expectile: float, steps: int = 600, seed: int = 0) -> float:
    torch.manual_seed(seed)
    data = TorchTransitions.from_buffer(random_walk_buffer(seed=seed))
    hilp = HILP(1, 16, 64, lr=1e-3, tau=0.005, gamma=0.98, expectile=expectile, mean_momentum=0.01)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = data.sample(128, gen)
        g = data.sample_goals(idx, 0.625, 0.99, gen)
        hilp.update(data.obs[idx], data.next_obs[idx], data.obs[g], (g == idx).float())
    xs = torch.linspace(-0.95, 0.95, 25)
    s, g = torch.meshgrid(xs, xs, indexing="ij")
    s, g = s.reshape(-1, 1), g.reshape(-1, 1)
    with torch.no_grad():
        dist = (hilp.phi.forward_member(s) - hilp.phi.forward_member(g)).norm(dim=-1).numpy()
    steps_apart = np.ceil((s - g).abs().numpy()[:, 0] / STEP - 1e-6)
    return float(spearmanr(dist, steps_apart).statistic)


def test_hilp_distance_grows_with_temporal_distance():
    """With an upper expectile (0.9) V approaches shortest-path values: Spearman 0.89-0.97 in our runs."""
    rho = _hilp_spearman(expectile=0.9)
    assert rho > 0.8, f"Spearman {rho:.3f}: feature distance does not order states by temporal distance"


def test_hilp_default_expectile_orders_states():
    """Expectile 0.5 (the default) regresses on the random walk's own values, a noisier proxy of
    temporal distance (Spearman 0.77-0.87 over training in our runs), so the bar is lower."""
    rho = _hilp_spearman(expectile=0.5)
    assert rho > 0.7, f"Spearman {rho:.3f}"


def test_successor_features_track_monte_carlo_returns():
    """ψ(s, μ(s,z), z)ᵀz against Monte-Carlo returns of r = φ̃(s')ᵀz under the same (fixed) actor.

    The TD target smooths the next action (noise 0.2, clip 0.3), so ψ estimates the return of the
    policy whose later actions carry that noise; the rollouts use the same noise and average 32 runs.
    Tolerance: γ = 0.9 makes returns lie within ±|φ̃ᵀz|/(1-γ) ≈ ±20 here; we ask for R² > 0.9 and a
    mean absolute error below 15% of the returns' std, which a TD bug (wrong done mask, no target
    update, wrong twin, missing γ) fails by a wide margin while function-approximation error at this
    budget stays well inside it.
    """
    torch.manual_seed(0)
    d, gamma = 4, 0.9
    buf = random_walk_buffer(episodes=60)
    data = TorchTransitions.from_buffer(buf)

    def feats(x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, x.pow(2) - 1 / 3, torch.sin(3 * x), torch.cos(3 * x) - 0.47], dim=-1)

    agent = SFAgent(1, 1, d, 64, lr=1e-3, tau=0.01, gamma=gamma, noise_std=0.2, noise_clip=0.3, actor_every=2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(3000):
        idx = data.sample(128, gen)
        z = math.sqrt(d) * torch.nn.functional.normalize(torch.randn(128, d, generator=gen), dim=-1)
        nxt = data.next_obs[idx]
        agent.update(data.obs[idx], data.actions[idx], nxt, 1.0 - data.terminated[idx], feats(nxt), z, train_actor=False)

    n, runs, horizon = 64, 32, 120
    x0 = torch.linspace(-0.9, 0.9, n).unsqueeze(-1)
    z = math.sqrt(d) * torch.nn.functional.normalize(torch.randn(n, d, generator=gen), dim=-1)
    with torch.no_grad():
        a0 = agent.actor(x0, z)
        pred = (agent.sf.psi(x0, a0, z) * z).sum(-1).min(0).values.numpy()
        x = line_step(x0.repeat(runs, 1), a0.repeat(runs, 1))
        zz = z.repeat(runs, 1)
        ret = torch.zeros(n * runs)
        for t in range(horizon):
            ret += gamma**t * (feats(x) * zz).sum(-1)
            noise = (torch.randn(x.shape, generator=gen) * 0.2).clamp(-0.3, 0.3)
            x = line_step(x, (agent.actor(x, zz) + noise).clamp(-1, 1))
        mc = ret.view(runs, n).mean(0).numpy()
    r2 = 1 - np.sum((pred - mc) ** 2) / np.sum((mc - mc.mean()) ** 2)
    mae = np.abs(pred - mc).mean()
    assert r2 > 0.9, f"R² {r2:.3f} of ψᵀz against Monte-Carlo returns"
    assert mae < 0.15 * mc.std(), f"mean abs error {mae:.3f} vs return std {mc.std():.3f}"


def test_rnd_reward_falls_on_repeated_states():
    torch.manual_seed(0)
    rnd = RND(2, hidden=64, out=32, lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    seen = torch.rand(200, 2, generator=gen) * torch.tensor([1.0, 2.0]) - torch.tensor([1.0, 1.0])  # x in [-1, 0]
    unseen = seen + torch.tensor([1.0, 0.0])  # x in [0, 1]
    rnd.obs_rms.update(torch.cat([seen, unseen]))
    rnd.err_rms.update(rnd.error(torch.cat([seen, unseen])).detach())
    before = rnd.reward(seen).mean().item()
    for _ in range(300):
        rnd.update(seen[torch.randint(0, 200, (64,), generator=gen)])
    after_seen, after_unseen = rnd.reward(seen).mean().item(), rnd.reward(unseen).mean().item()
    # updates also refresh the error std, which only shrinks as errors fall, so the rewards stay comparable
    assert after_seen < 0.3 * before, (before, after_seen)
    assert after_seen < 0.5 * after_unseen, (after_seen, after_unseen)


def test_rnd_raw_error_falls():
    torch.manual_seed(1)
    rnd = RND(3, hidden=64, out=32, lr=1e-3)
    x = torch.randn(100, 3)
    rnd.obs_rms.update(x)
    e0 = rnd.error(x).mean().item()
    for _ in range(200):
        rnd.update(x)
    assert rnd.error(x).mean().item() < 0.2 * e0


# ------------------------------------------------------------------ full pipeline on a user embodiment


class LineEnv(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, render_mode=None):
        self.render_mode = render_mode
        self.x = 0.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1, 1))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + STEP * float(np.asarray(action).reshape(-1)[0]), -1, 1))
        return np.array([self.x], np.float32), -abs(self.x), False, False, {}


@pytest.fixture()
def line_embodiment():
    from forge.tasks import gym_task, unregister

    if "ForgeTestLine-v0" not in gym.registry:
        gym.register("ForgeTestLine-v0", entry_point=LineEnv, max_episode_steps=50)
    task = gym_task("test-line", "ForgeTestLine-v0", fitness=lambda s: float(np.mean(s["env_reward"])), embodiment="test-line")
    yield task
    unregister("test-line")


def test_pretrain_pipeline_on_line(tmp_path, line_embodiment):
    from forge.prior import PriorConfig, SkillPrior, pretrain

    cfg = PriorConfig.from_preset("cpu", train_steps=120, feature_dim=8, hidden_dim=32, batch_size=64, cov_refresh=50,
                             cov_samples=500, threads=1,
                             **{"explore.steps": 600, "explore.seed_steps": 300, "phi.hidden_dim": 32,
                                "explore.hidden_dim": 32, "rnd.hidden": 32, "rnd.out": 16, "explore.batch_size": 64,
                                "phi.mean_momentum": 0.05})
    prior = pretrain("test-line", cfg, tmp_path / "prior", progress=False)
    assert len(prior.buffer) == 600 and prior.buffer.num_episodes == 12
    assert prior.manifest["training"]["explore"]["agent_updates"] > 0  # TD3 ran after the seed steps
    loaded = SkillPrior.load(tmp_path / "prior")
    obs = torch.linspace(-1, 1, 7).unsqueeze(-1)
    assert torch.equal(prior.features(obs), loaded.features(obs))
    # the centring is frozen at the buffer mean (an EMA of batch means, so close, not equal)
    obs_all = torch.as_tensor(np.asarray(loaded.buffer.observations))
    raw = loaded.phi(obs_all).detach()
    assert loaded.features(obs_all).mean(0).norm() < 0.5 * raw.mean(0).norm()
    # Σ is E[φ̃φ̃ᵀ] of the final features and its pseudo-inverse is consistent
    assert torch.allclose(loaded.cov @ loaded.cov_pinv @ loaded.cov, loaded.cov, atol=1e-3 * loaded.cov.abs().max().item())


def test_explore_envs_reuse_only_cycling_factories():
    from forge.prior.explore_envs import ExploreEnvs

    made: list[str] = []

    def factory(ids):
        def make(i: int):
            made.append(ids(i))
            return gym.make(ids(i))
        return make

    if "ForgeTestLine-v0" not in gym.registry:
        gym.register("ForgeTestLine-v0", entry_point=LineEnv, max_episode_steps=50)
    if "ForgeTestLine-v1" not in gym.registry:
        gym.register("ForgeTestLine-v1", entry_point=LineEnv, max_episode_steps=20)
    one = ExploreEnvs(factory(lambda i: "ForgeTestLine-v0"))
    assert len(one.cycle) == 1 and one.get(7) is one.get(0)
    two = ExploreEnvs(factory(lambda i: f"ForgeTestLine-v{i % 2}"))
    assert len(two.cycle) == 2 and two.get(3) is two.get(1) and two.get(2) is not two.get(1)
    made.clear()
    other = ExploreEnvs(factory(lambda i: f"ForgeTestLine-v{int(i >= 3)}"))  # changes after 3 episodes
    assert other.cycle is None
    other.get(5)
    assert made[-1] == "ForgeTestLine-v1"  # built fresh for that episode


@pytest.mark.parametrize("sf_terminations", [1, 0])
def test_sf_terminations_decides_whether_psi_bootstraps_through_a_fall(sf_terminations):
    """With ``sf_terminations=1`` ψ's targets stop at terminated rows (not_done 0 there); with 0 every
    row bootstraps, so a fall is valued by the state it reaches rather than by nothing."""
    from forge.prior import PriorConfig
    from forge.prior.pretrain import PriorTrainer

    buf = EpisodeBuffer(1, 1, {})
    walk = random_walk_buffer(episodes=6, length=20)
    for e in range(6):  # every episode ends in a termination
        sl = slice(20 * e, 20 * (e + 1))
        buf.add_episode(walk.observations[sl], walk.actions[sl], walk.next_observations[sl], True, False)
    cfg = PriorConfig.from_preset("cpu", feature_dim=4, hidden_dim=16, batch_size=120, cov_refresh=10, cov_samples=60,
                                  sf_terminations=sf_terminations, **{"phi.hidden_dim": 16})
    trainer = PriorTrainer(buf, cfg, np.zeros(1, np.float32), np.ones(1, np.float32))
    seen = []
    update = trainer.agent.update

    def recording_update(obs, act, nxt, not_done, *args, **kwargs):
        seen.append(not_done.clone())
        return update(obs, act, nxt, not_done, *args, **kwargs)

    trainer.agent.update = recording_update
    for _ in range(5):
        trainer.step()
    not_done = torch.cat(seen)
    if sf_terminations:
        assert set(not_done.tolist()) == {0.0, 1.0} and 0 < (not_done == 0).sum() < len(not_done) // 5
    else:
        assert bool((not_done == 1.0).all())


def test_sf_terminations_is_checked():
    from forge.errors import ConfigError
    from forge.prior import PriorConfig

    with pytest.raises(ConfigError, match="sf_terminations must be 0 or 1"):
        PriorConfig.from_preset("cpu", sf_terminations=2)


def test_pretraining_uses_one_thread_unless_told_so_the_load_cannot_change_a_prior(monkeypatch):
    """The thread count changes a prior's numbers, so by default it is fixed, not read from the load."""
    import os

    from forge.prior import PriorConfig
    from forge.prior.pretrain import set_threads

    before = torch.get_num_threads()
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    try:
        for load in (0.0, 3.2):
            monkeypatch.setattr(os, "getloadavg", lambda load=load: (load, load, load), raising=False)
            assert set_threads(PriorConfig()) == 1 and torch.get_num_threads() == 1  # quiet or busy: one
            assert set_threads(PriorConfig(threads=3)) == 3 and torch.get_num_threads() == 3
        assert set_threads(PriorConfig(threads=0)) == 5  # asked to follow the load: 8 cores, 3 busy
        monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0), raising=False)
        assert set_threads(PriorConfig(threads=0)) == 8
    finally:
        torch.set_num_threads(before)
