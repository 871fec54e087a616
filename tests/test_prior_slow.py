"""Learning checks of a real (small) cheetah prior. Minutes on two cores: run with ``-m slow``."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cheetah_prior(tmp_path_factory):
    from forge.prior import PriorConfig, pretrain

    cfg = PriorConfig.from_preset("cpu", train_steps=3000, **{"explore.steps": 10_000})
    return pretrain("cheetah", cfg, tmp_path_factory.mktemp("slow") / "cheetah", progress=False)


# Not tested here: feature distance against *elapsed* steps along recorded cheetah episodes. Running
# and flailing are periodic, so states 100 steps apart are often close; elapsed time is not the
# shortest-path temporal distance HILP learns (Spearman 0.14 for gaps up to 100 steps, 0.38 up to 10,
# on the 30K/10K prior). The line-world tests in test_prior_learning.py check the distance property
# where the true temporal distance is known.


def test_forward_velocity_is_linear_in_features(cheetah_prior):
    """An early prototype's least-squares fit of forward velocity on φ̃ reached R² 0.65-0.80 in the prototype;
    our 30K/10K cpu prior gives 0.59 held out, so a third of the budget must still clear 0.3."""
    nxt = torch.as_tensor(np.asarray(cheetah_prior.buffer.next_observations))
    f = cheetah_prior.features(nxt).double()
    r = nxt[:, 8].double()
    perm = torch.randperm(len(r), generator=torch.Generator().manual_seed(0))
    tr, te = perm[: int(0.8 * len(r))], perm[int(0.8 * len(r)) :]
    z = torch.linalg.lstsq(f[tr], r[tr].unsqueeze(-1)).solution[:, 0]
    pred = f[te] @ z
    r2 = 1 - ((pred - r[te]) ** 2).sum() / ((r[te] - r[te].mean()) ** 2).sum()
    assert r2 > 0.3, f"held-out R² {float(r2):.3f}"
