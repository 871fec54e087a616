"""n-step returns over the fine-tuning ring (``AdaptConfig.n_step``): sums checked by hand."""

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.finetune import OnlineBuffer
from forge.adapt.nstep import n_step_rows
from forge.errors import ConfigError

GAMMA = 0.5


def ring(capacity: int, rows: list[tuple[float, bool, bool]]) -> OnlineBuffer:
    """Rows of (reward, terminated, truncated); row i's next_obs and phi_next hold i + 1 (phi: 10 * (i + 1))."""
    buffer = OnlineBuffer(capacity, obs_dim=1, act_dim=1, feat_dim=1, device="cpu")
    for i, (reward, terminated, truncated) in enumerate(rows):
        one = torch.tensor([float(i)])
        buffer.add(one, one, one + 1, 10 * (one + 1), reward, terminated, truncated)
    return buffer


def test_a_row_sums_n_rewards_and_features_and_bootstraps_n_steps_on():
    buffer = ring(8, [(1.0, False, False), (2.0, False, False), (4.0, False, False), (8.0, False, False)])
    out = n_step_rows(buffer, torch.tensor([0]), 3, GAMMA)
    assert out.reward.item() == pytest.approx(1 + 0.5 * 2 + 0.25 * 4)
    assert out.phi_next.item() == pytest.approx(10 * (1 + 0.5 * 2 + 0.25 * 3))
    assert out.next_obs.item() == 3.0  # the state after row 2
    assert out.discount.item() == pytest.approx(GAMMA ** 3)
    assert out.steps.item() == 3


def test_sums_stop_after_a_termination_and_after_a_cut_episode():
    rows = [(1.0, False, False), (2.0, True, False),  # episode 1 terminates at row 1
            (4.0, False, False), (8.0, False, True),  # episode 2 is cut (time limit) at row 3
            (16.0, False, False), (32.0, False, False)]
    buffer = ring(8, rows)
    out = n_step_rows(buffer, torch.tensor([0, 2, 3]), 4, GAMMA)
    assert out.reward.tolist() == pytest.approx([1 + 0.5 * 2, 4 + 0.5 * 8, 8])
    assert out.steps.tolist() == [2, 2, 1]
    assert out.discount.tolist() == pytest.approx([0.0, GAMMA ** 2, GAMMA])  # a cut episode still bootstraps
    assert out.next_obs[:, 0].tolist() == [2.0, 4.0, 4.0]


def test_sums_stop_at_the_newest_row_and_never_read_an_older_lap():
    # capacity 4, six rows written: the ring holds rows 2..5 at positions 2, 3, 0, 1; position 1 is newest
    buffer = ring(4, [(float(2 ** i), False, False) for i in range(6)])
    out = n_step_rows(buffer, torch.tensor([3, 1]), 3, GAMMA)
    # position 3 holds row 3: rows 3, 4, 5 (positions 3, 0, 1) follow in time
    assert out.reward[0].item() == pytest.approx(8 + 0.5 * 16 + 0.25 * 32)
    # position 1 holds row 5, the newest: nothing after it, position 2 is an older row 2
    assert out.reward[1].item() == 32.0 and out.steps[1].item() == 1
    assert out.discount[1].item() == pytest.approx(GAMMA)


def test_one_step_is_the_plain_row():
    buffer = ring(4, [(3.0, True, False), (5.0, False, False)])
    out = n_step_rows(buffer, torch.tensor([0, 1]), 1, GAMMA)
    assert out.reward.tolist() == [3.0, 5.0]
    assert out.discount.tolist() == pytest.approx([0.0, GAMMA])


def test_n_step_must_be_at_least_one():
    with pytest.raises(ConfigError, match="n_step"):
        AdaptConfig(n_step=0)


def test_the_learner_trains_online_rows_on_n_step_targets_and_relabeled_rows_on_one_step(shipped_prior):
    from helpers import forward_velocity_tuner

    tuner = forward_velocity_tuner(shipped_prior, n_step=3, batch_size=32)
    gamma = tuner.cfg.gamma
    seen = []
    batch = tuner._batch
    tuner._batch = lambda online: seen.append(batch(online)) or seen[-1]
    tuner.train(400)
    discount = torch.cat([rows[5] for rows in seen])
    n_on = tuner.n_on
    online_discounts = torch.cat([rows[5][:n_on] for rows in seen])
    offline_discounts = torch.cat([rows[5][n_on:] for rows in seen])
    assert discount.numel() == len(seen) * 32 and 0 < n_on < 32
    # the cheetah never terminates: an online row bootstraps gamma^3 on, gamma^1-2 at the newest rows
    powers = torch.tensor([gamma ** k for k in (1, 2, 3)])
    assert bool(((online_discounts[:, None] - powers).abs().min(1).values < 1e-6).all())
    assert ((online_discounts - gamma ** 3).abs() < 1e-6).float().mean() > 0.9
    assert offline_discounts.max().item() == pytest.approx(gamma)
