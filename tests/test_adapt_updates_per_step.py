"""The update-to-data ratio (``updates_per_step``): how many gradient updates each env step buys."""

from __future__ import annotations

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.errors import ConfigError

from helpers import forward_velocity_tuner as _tuner


def _adam_steps(optimizer: torch.optim.Optimizer) -> int:
    return int(next(iter(optimizer.state.values()))["step"])


def test_each_env_step_buys_that_many_critic_updates_and_the_delay_counts_them(shipped_prior):
    torch.set_num_threads(1)
    counts = {}
    for per_step, delay in ((1, 1), (2, 1), (3, 3)):
        tuner = _tuner(shipped_prior, updates_per_step=per_step, actor_delay=delay)
        tuner.train(300)  # updates begin at step 30 (a tenth of the budget): 271 env steps learn
        counts[per_step, delay] = (tuner.updates, _adam_steps(tuner.sf_opt), _adam_steps(tuner.actor_opt))
    assert counts[1, 1] == (271, 271, 271)
    assert counts[2, 1] == (542, 542, 542)
    assert counts[3, 3] == (813, 813, 271)  # one actor update per env step, as with the ratio at 1


def test_more_updates_per_step_train_other_networks_reproducibly(shipped_prior):
    torch.set_num_threads(1)
    params = {}
    for name, per_step in (("once", 1), ("twice", 2), ("twice again", 2)):
        tuner = _tuner(shipped_prior, updates_per_step=per_step)
        tuner.train(200)
        params[name] = [p.detach().clone() for p in tuner.sf.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(params["twice"], params["twice again"]))
    assert not all(torch.equal(a, b) for a, b in zip(params["once"], params["twice"]))
    assert AdaptConfig.from_preset("cpu").updates_per_step == 1
    with pytest.raises(ConfigError, match="updates_per_step must be at least 1"):
        AdaptConfig(updates_per_step=0)
