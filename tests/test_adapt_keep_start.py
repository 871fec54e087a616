"""Keeping the start: the actor warm-up (the critic learns the child's reward first while the
inherited actor waits) and the anchor (the actor is pulled towards the actor it started from)."""

from __future__ import annotations

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.finetune import SFFineTuner
from forge.errors import ConfigError

from helpers import forward_velocity_tuner as _tuner


def _actor_state(tuner: SFFineTuner) -> list[torch.Tensor]:
    return [p.detach().clone() for p in tuner.actor.parameters()]


def test_the_actor_waits_for_its_warmup_while_psi_learns(shipped_prior):
    torch.set_num_threads(1)
    waiting = _tuner(shipped_prior, actor_warmup=1000)
    before, psi_before = _actor_state(waiting), [p.detach().clone() for p in waiting.sf.parameters()]
    waiting.train(400)  # updates begin at step 40 (a tenth of the budget): 361, all within the warm-up
    assert waiting.updates == 361
    assert all(torch.equal(a, b) for a, b in zip(before, _actor_state(waiting)))
    assert not all(torch.equal(a, b) for a, b in zip(psi_before, waiting.sf.parameters()))
    eager = _tuner(shipped_prior, actor_warmup=100)
    before = _actor_state(eager)
    eager.train(400)
    assert not all(torch.equal(a, b) for a, b in zip(before, _actor_state(eager)))
    with pytest.raises(ConfigError, match="adapt.actor_warmup must be 0 or more"):
        AdaptConfig(actor_warmup=-5)


def test_the_anchor_keeps_the_actor_near_the_one_it_started_from(shipped_prior):
    torch.set_num_threads(1)
    states = torch.as_tensor(shipped_prior.buffer.observations[:512], dtype=torch.float32)
    drift = {}
    for anchor in (0.0, 10.0):
        tuner = _tuner(shipped_prior, actor_anchor=anchor)
        start = [p.detach().clone() for p in tuner.actor.parameters()]
        z_hat = tuner.fit.z_hat
        with torch.no_grad():
            before = tuner.actor(states, z_hat.expand(len(states), -1))
        tuner.train(600)
        with torch.no_grad():
            drift[anchor] = float((tuner.actor(states, z_hat.expand(len(states), -1)) - before).pow(2).mean())
        assert (tuner.actor_start is None) == (anchor == 0.0)
        if tuner.actor_start is not None:  # the anchor itself never moves
            assert all(torch.equal(a, b) for a, b in zip(start, tuner.actor_start.parameters()))
    assert drift[10.0] < 0.5 * drift[0.0], drift
    with pytest.raises(ConfigError, match="adapt.actor_anchor must be 0 or more"):
        AdaptConfig(actor_anchor=-1.0)
