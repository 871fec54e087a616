"""Networks, presets and the SkillPrior artifact (save -> load gives identical outputs, no pickle)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from forge.errors import ConfigError, ForgeError
from forge.prior import Actor, EpisodeBuffer, FeatureNet, PriorConfig, SkillPrior, SuccessorFeatures
from forge.prior.artifact import NETWORKS


def test_presets_and_overrides():
    cpu, paper = PriorConfig.from_preset("cpu"), PriorConfig.from_preset("paper")
    assert (cpu.hidden_dim, cpu.batch_size, cpu.feature_dim) == (256, 256, 50)
    assert (paper.hidden_dim, paper.batch_size, paper.lr, paper.phi.lr, paper.sf_tau, paper.gamma, paper.train_steps) == (
        1024, 1024, 1e-4, 5e-4, 0.01, 0.98, 1_000_000)
    assert paper.phi.tau == 0.005 and paper.phi.p_future_goal == 0.625 and paper.explore.seed_steps == 4000
    assert PriorConfig.from_preset("cpu", batch_size=64).batch_size == 64
    assert PriorConfig().preset == "cpu" and paper.preset == "paper"  # the field is a name, not the constructor
    assert cpu.with_strings(["lr=0.001", "train_steps=5", "device=cpu"]).lr == 0.001
    with pytest.raises(ConfigError, match="unknown prior preset"):
        PriorConfig.from_preset("huge")
    with pytest.raises(ConfigError, match="unknown prior setting"):
        PriorConfig.from_preset("cpu", hiden_dim=3)
    with pytest.raises(ConfigError, match="setting batch_size must be a whole number, got 'big'"):
        cpu.with_strings(["batch_size=big"])
    assert cpu.with_strings(["phi.lr=1e-4", "phi.expectile=1"]).phi.lr == 1e-4  # exponent notation is a number
    assert isinstance(cpu.with_strings(["phi.expectile=1"]).phi.expectile, float)
    with pytest.raises(ConfigError):
        PriorConfig.from_preset("cpu", gamma=1.0)
    with pytest.raises(ConfigError, match="batch_size"):
        PriorConfig(batch_size=1)  # validated when made, not only through replace()
    with pytest.raises(ConfigError, match="setting seed must be a whole number"):
        PriorConfig(seed=1.5)
    with pytest.raises(ConfigError, match="unknown prior setting"):
        PriorConfig.from_dict({**cpu.to_dict(), "hiden_dim": 3})
    assert PriorConfig.from_dict({**cpu.to_dict(), "extra": {}}) == cpu  # a key older priors held
    # a prior written before the settings were grouped records them by flat names, and without the
    # settings added since: it reads back as it was made
    flat = {"preset": "cpu", "seed": 2, "explore_steps": 900, "seed_steps": 300, "rnd_hidden": 64, "obs_clip": 4.0,
            "phi_lr": 1e-3, "expectile": 0.7, "phi_hidden_dim": 64, "explore_truncate_stuck": 1}
    old = PriorConfig.from_dict(flat)
    assert (old.explore.steps, old.explore.seed_steps, old.rnd.hidden, old.rnd.obs_clip) == (900, 300, 64, 4.0)
    assert (old.phi.lr, old.phi.expectile, old.phi.hidden_dim, old.explore.truncate_stuck) == (1e-3, 0.7, 64, 1)
    assert old.phi.bound_targets == 0 and old.phi.loss == "mse"  # made before targets were bounded
    assert old.explore.episode_steps == 0 and old.explore.restart_prob == 0.0
    # new settings are named by path everywhere; the flat names still work in replace and --set
    assert cpu.replace(**{"explore.steps": 5}) == cpu.replace(explore_steps=5) == cpu.with_strings(["explore_steps=5"])
    assert cpu.flat()["explore.steps"] == 30_000 and cpu.to_dict()["explore"]["steps"] == 30_000
    with pytest.raises(ConfigError, match="unknown prior setting.*explore.stepz"):
        cpu.with_strings(["explore.stepz=5"])
    with pytest.raises(ConfigError, match="prior setting explore must be of type ExploreConfig"):
        PriorConfig(explore={"steps": 5})
    with pytest.raises(Exception):
        cpu.lr = 1.0  # frozen
    assert PriorConfig.from_dict(json.loads(json.dumps(cpu.to_dict()))) == cpu


def test_network_shapes_and_residual_head():
    phi = FeatureNet(7, 5, 32)
    actor = Actor(7, 3, 5, 32)
    sf = SuccessorFeatures(7, 3, 5, 32)
    obs, z = torch.randn(11, 7), torch.randn(11, 5)
    assert phi(obs).shape == (11, 5)
    a = actor(obs, z)
    assert a.shape == (11, 3) and a.abs().max() <= 1.0
    out = sf(obs, a, z)
    assert out.shape == (2, 11, 6)
    assert torch.all(out[..., -1] == 0.0)  # residual head starts at zero
    assert sf.net.l1.weight.shape == (2, 7 + 3 + 5, 32)  # one batched ensemble, not two modules
    w = sf.net.l1.weight[0]
    torch.testing.assert_close(w @ w.T, torch.eye(15), atol=1e-4, rtol=0)  # orthogonal init (15 x 32)
    twins = FeatureNet(7, 5, 32, n_nets=2)
    assert twins(obs).shape == (2, 11, 5)
    torch.testing.assert_close(twins.member(1)(obs), twins(obs)[1])
    torch.testing.assert_close(twins.forward_member(obs, 1), twins(obs)[1])


def test_one_shared_skill_gives_the_same_outputs_and_gradients():
    """Fine-tuning passes one skill (z_dim,) for the whole batch; folding it into the first layer's
    bias must be the same function as concatenating it to every row, gradients included."""
    torch.manual_seed(1)
    actor, sf = Actor(7, 3, 5, 32), SuccessorFeatures(7, 3, 5, 32)
    with torch.no_grad():
        sf.net.l3.weight.normal_()  # a non-zero residual head
    obs, z, w = torch.randn(11, 7), torch.randn(5), torch.randn(5)
    rows = z.expand(11, 5)
    torch.testing.assert_close(actor(obs, z), actor(obs, rows))
    a = actor(obs, z).detach()
    torch.testing.assert_close(sf(obs, a, z), sf(obs, a, rows))
    torch.testing.assert_close(sf(obs, a, z, member=1), sf(obs, a, rows)[1:])
    full = sf(obs, a, rows)
    torch.testing.assert_close(sf.value(obs, a, z, w), full[..., :5] @ w + full[..., 5])
    torch.testing.assert_close(sf.value(obs, a, z, w, residual=False), full[..., :5] @ w)
    grads = []
    for skill in (z, rows):
        actor.zero_grad()
        sf.zero_grad()
        (sf.value(obs, actor(obs, skill), z, w).sum() + sf(obs, a, skill).square().sum()).backward()
        grads.append([p.grad.clone() for p in [*actor.parameters(), *sf.parameters()]])
    for g_folded, g_rows in zip(*grads):
        torch.testing.assert_close(g_folded, g_rows, rtol=1e-3, atol=1e-4)  # float32 summation order


def _prior(obs_dim=6, act_dim=2, d=4) -> SkillPrior:
    torch.manual_seed(0)
    buf = EpisodeBuffer(obs_dim, act_dim, {"extra": (2,)})
    rng = np.random.default_rng(0)
    buf.add_episode(rng.normal(size=(20, obs_dim)), rng.uniform(-1, 1, (20, act_dim)), rng.normal(size=(20, obs_dim)),
                    False, True, {"extra": rng.normal(size=(20, 2))})
    phi, actor, sf = FeatureNet(obs_dim, d, 16), Actor(obs_dim, act_dim, d, 16), SuccessorFeatures(obs_dim, act_dim, d, 16)
    phi.set_normaliser(torch.full((obs_dim,), 0.3), torch.full((obs_dim,), 2.0))
    with torch.no_grad():
        sf.net.l3.weight.add_(0.1)  # make the residual head non-zero so a load bug would show
    cov = torch.eye(d) * 2.0
    return SkillPrior(phi, actor, sf, torch.arange(d, dtype=torch.float32), cov, torch.linalg.pinv(cov), buf,
                      PriorConfig.from_preset("cpu", feature_dim=d), {"embodiment": "test", "action_centre": [0.5, 0.0],
                                                                 "action_half_range": [0.5, 1.0]})


def test_save_load_identical_outputs(tmp_path):
    prior = _prior()
    prior.save(tmp_path / "p")
    assert (tmp_path / "p" / NETWORKS).read_bytes()[:8]  # safetensors header, not a pickle
    back = SkillPrior.load(tmp_path / "p")
    obs, z = torch.randn(9, 6), torch.randn(9, 4)
    assert torch.equal(prior.features(obs), back.features(obs))
    assert torch.equal(prior.actor(obs, z), back.actor(obs, z))
    a = torch.rand(9, 2)
    assert torch.equal(prior.sf(obs, a, z), back.sf(obs, a, z))
    assert torch.equal(back.cov_pinv, prior.cov_pinv) and torch.equal(back.phi_mean, prior.phi_mean)
    np.testing.assert_array_equal(back.buffer.fields["extra"], prior.buffer.fields["extra"])
    assert back.config == prior.config and back.manifest["embodiment"] == "test"
    # act: env-space actions through the recorded centre/half-range
    act = back.act(obs[0].numpy(), z[0].numpy())
    unit = prior.actor(obs[:1], z[:1])[0].detach().numpy()
    np.testing.assert_allclose(act, np.array([0.5, 0.0]) + np.array([0.5, 1.0]) * unit, rtol=1e-6)
    assert back.act(obs.numpy(), z[0].numpy()).shape == (9, 2)


def test_prior_moves_to_a_device_and_keeps_its_buffer_on_the_host():
    prior = _prior()
    assert prior.to("cpu") is prior  # already there: no copy
    moved = prior.to("meta")  # a device without memory: checks the move without needing a GPU
    tensors = [moved.phi_mean, moved.cov, moved.cov_pinv]
    tensors += [t for m in (moved.phi, moved.actor, moved.sf) for t in [*m.parameters(), *m.buffers()]]
    assert all(t.device.type == "meta" for t in tensors)
    assert moved.device.type == "meta" and moved.buffer is prior.buffer and moved.manifest == prior.manifest
    assert prior.device.type == "cpu" and prior.phi.obs_loc.device.type == "cpu"  # the original is untouched

def test_features_are_centred_and_gradient_free():
    prior = _prior()
    obs = torch.randn(3, 6, requires_grad=True)
    f = prior.features(obs)
    assert not f.requires_grad
    torch.testing.assert_close(f, prior.phi(obs).detach() - prior.phi_mean)


def test_load_missing_prior_says_how_to_make_one(tmp_path):
    with pytest.raises(ForgeError, match="forge pretrain"):
        SkillPrior.load(tmp_path / "nothing")
