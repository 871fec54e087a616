"""The successor-feature TD targets that pretraining and fine-tuning share, on hand-computed numbers."""

from __future__ import annotations

import torch

from forge.prior.networks import sf_td_targets, smoothed_target_action


def _twin_outputs() -> torch.Tensor:
    # two twins, two rows, d = 2 features plus the residual column
    return torch.tensor([
        [[1.0, 0.0, 0.5], [0.0, 2.0, 0.0]],
        [[0.0, 1.0, 0.0], [1.0, 1.0, -2.0]],
    ])


def test_pretraining_targets_follow_the_twin_with_the_smaller_psi_value_per_row():
    out = _twin_outputs()
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0]])  # one skill per row
    feats = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    not_done = torch.tensor([1.0, 0.0])
    t = sf_td_targets(out, feats, not_done, 0.5, z)
    # row 0: psi^T z = 1 (twin 0) vs 0 (twin 1) -> twin 1's psi (0, 1); row 1 is terminal
    assert torch.allclose(t.psi, torch.tensor([[0.1, 0.2 + 0.5 * 1.0], [0.3, 0.4]]))
    assert t.residual is None and t.q is None


def test_fine_tuning_targets_judge_the_twins_by_psi_plus_residual_and_use_the_true_reward():
    out = _twin_outputs()
    z = torch.tensor([1.0, 1.0])  # one skill for the batch
    feats = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    reward = torch.tensor([1.0, -1.0])
    not_done = torch.ones(2)
    t = sf_td_targets(out, feats, not_done, 0.5, z, reward=reward, residual=True)
    # values: row 0: 1.5 vs 1.0 -> twin 1 (psi (0, 1), res 0); row 1: 2.0 vs 0.0 -> twin 1 (psi (1, 1), res -2)
    assert torch.allclose(t.psi, torch.tensor([[0.1, 0.7], [0.8, 0.9]]))
    assert torch.allclose(t.residual, torch.tensor([1.0 - 0.3 + 0.0, -1.0 - 0.7 + 0.5 * -2.0]))
    assert torch.allclose(t.q, torch.tensor([1.0 + 0.5 * 1.0, -1.0 + 0.5 * (2.0 - 2.0)]))
    # without the residual head the same rows pick by psi alone: row 1 then takes twin 0 (2.0 vs 2.0 tie -> 0)
    plain = sf_td_targets(out, feats, not_done, 0.5, z, reward=reward)
    assert plain.residual is None
    assert torch.allclose(plain.q, torch.tensor([1.0 + 0.5 * 1.0, -1.0 + 0.5 * 2.0]))


def test_the_smoothed_target_action_stays_in_the_box_and_its_noise_is_clipped():
    class Constant(torch.nn.Module):
        def forward(self, obs, z):
            return torch.full((obs.shape[0], 3), 0.95)

    g = torch.Generator().manual_seed(0)
    a = smoothed_target_action(Constant(), torch.zeros(1000, 4), torch.zeros(2), 1.0, 0.1, g)
    assert a.max() <= 1.0 and a.min() >= 0.85 - 1e-6
    assert (a == 1.0).any()  # clipped to the action box
