"""Closed-form skill inference recovers a known skill and reports how well the reward is explained."""

import numpy as np
import pytest
import torch

from forge.adapt.skill import fit_skill, normalize_skill, refit_skill


def _features(n=5000, d=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, d, generator=g), g


def test_least_squares_recovers_a_known_skill():
    phi, g = _features()
    z_true = torch.randn(50, generator=g)
    r = phi @ z_true + 0.1 * torch.randn(phi.shape[0], generator=g)
    fit = fit_skill(phi, r)
    cos = torch.nn.functional.cosine_similarity(fit.z, z_true, dim=0)
    assert cos > 0.99
    assert fit.r2 > 0.99
    assert fit.z_hat.norm() == pytest.approx(np.sqrt(50), rel=1e-5)


def test_unexplainable_reward_has_low_r2():
    phi, g = _features()
    r = torch.randn(phi.shape[0], generator=g)  # independent of the features
    assert fit_skill(phi, r).r2 < 0.05


def test_refit_equals_a_fit_on_all_rows():
    phi, g = _features(n=3000)
    z_true = torch.randn(50, generator=g)
    r = phi @ z_true + torch.randn(3000, generator=g)
    first = fit_skill(phi[:1000], r[:1000])
    both = refit_skill(first, phi[1000:], r[1000:], ridge=1e-6)
    direct = fit_skill(phi, r)
    assert torch.allclose(both.z, direct.z, atol=1e-5)
    assert both.count == 3000


def test_normalize_keeps_direction_on_the_sqrt_d_sphere():
    z = torch.tensor([3.0, 4.0])
    assert torch.allclose(normalize_skill(z), torch.tensor([0.6, 0.8]) * np.sqrt(2))


def test_r2_from_sufficient_statistics_matches_a_direct_computation():
    phi, g = _features(n=2000, d=10)
    r = phi[:, 0] * 2.0 + torch.randn(2000, generator=g)
    fit = refit_skill(fit_skill(phi[:500], r[:500]), phi[500:], r[500:], ridge=1e-6)
    residual = r.double() - phi.double() @ fit.z.double()
    direct = 1 - float((residual**2).sum()) / float(((r.double() - r.double().mean()) ** 2).sum())
    assert fit.r2 == pytest.approx(direct, abs=1e-4)
    assert 0.7 < fit.r2 < 0.9  # signal variance 4, noise variance 1 -> R^2 = 0.8


def test_intercept_recovers_z_and_the_mean_reward_and_refits_exactly():
    torch.manual_seed(3)
    phi = torch.randn(4000, 8)
    phi = phi - phi.mean(0)  # centred, as phi~ is
    z_true = torch.randn(8)
    r = phi @ z_true + 2.5 + 0.01 * torch.randn(4000)
    plain = fit_skill(phi, r)
    fit = fit_skill(phi, r, intercept=True)
    assert fit.bias == pytest.approx(2.5, abs=0.01)
    assert torch.allclose(fit.z, z_true, atol=0.01)
    assert fit.r2 > 0.999 and plain.r2 < fit.r2  # the constant is unexplained variance without b
    both = refit_skill(fit_skill(phi[:1500], r[:1500], intercept=True), phi[1500:], r[1500:], ridge=1e-6)
    assert torch.allclose(both.z, fit.z, atol=1e-5) and both.bias == pytest.approx(fit.bias, abs=1e-6)
    assert both.r2 == pytest.approx(fit.r2, abs=1e-9)
