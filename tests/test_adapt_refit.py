"""When the fine-tuner re-fits z*: every ``refit_every`` steps while no online row has been overwritten,
except at the budget's last step (no update follows it, so the returned actor keeps the z* it trained
with). A run of budget B therefore returns the networks a longer run holds at step B, one refit behind."""

from __future__ import annotations

import torch

from forge.adapt.finetune import OnlineBuffer

from helpers import forward_velocity_tuner as _tuner


def test_a_ring_filled_exactly_to_capacity_has_not_wrapped():
    ring = OnlineBuffer(3, obs_dim=2, act_dim=1, feat_dim=2, device="cpu")
    row = torch.zeros(2)
    for _ in range(3):
        ring.add(row, torch.zeros(1), row, row, 0.0, False)
    assert (ring.size, ring.pos, ring.added, ring.wrapped) == (3, 0, 3, False)
    ring.add(row, torch.zeros(1), row, row, 0.0, False)
    assert (ring.size, ring.pos, ring.added, ring.wrapped) == (3, 1, 4, True)


def test_a_budget_returns_a_longer_runs_networks_at_that_step_without_the_last_refit(shipped_prior):
    torch.set_num_threads(1)
    settings = dict(refit_every=200, batch_size=32)  # updates begin at step 32 in both runs
    short = _tuner(shipped_prior, **settings).train(600)
    assert [f["env_steps"] for f in short.metrics["skill_fits"]] == [0, 200, 400]  # none at the last step

    longer = _tuner(shipped_prior, **settings)
    seen: dict[str, object] = {"steps": 0}

    def at_step(n: int) -> None:
        seen["steps"] += n
        if seen["steps"] == 600:
            seen["actor"] = [p.detach().clone() for p in longer.actor.parameters()]

    out = longer.train(1200, at_step)
    fits = {f["env_steps"]: f for f in out.metrics["skill_fits"]}
    assert sorted(fits) == [0, 200, 400, 600, 800, 1000]
    assert short.fit.count == fits[400]["rows"] < fits[600]["rows"]  # the short run's z* is the refit at 400
    assert short.fit.to_dict() == {k: fits[400][k] for k in ("r2", "z_norm", "rows", "bias")}
    assert all(torch.equal(a, b) for a, b in zip(short.actor.parameters(), seen["actor"]))
