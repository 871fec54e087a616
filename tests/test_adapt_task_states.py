"""Relabeling only the prior states a task's episodes can be in (``TaskSpec.task_states``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from forge.adapt.finetune import SFFineTuner
from forge.errors import ForgeError
from forge.tasks import get_task
from forge.tasks.builtin import humanoid_upright

from helpers import forward_velocity_tuner


def _tuner(prior, task, **settings) -> SFFineTuner:
    return forward_velocity_tuner(prior, task, relabel_size=100_000, **settings)  # every row of the buffer


def test_only_rows_that_start_inside_are_relabeled_and_leaving_ends_them(tiny_prior):
    torch.set_num_threads(1)
    buffer = tiny_prior.buffer
    height = np.asarray(buffer.observations)[:, 0]
    line = float(np.median(height))  # "the task's states": the cheetah's torso above its median height
    task = dataclasses.replace(get_task("cheetah-run"), task_states=lambda obs: np.asarray(obs)[..., 0] > line)
    inside = height > line
    next_inside = np.asarray(buffer.next_observations)[:, 0] > line
    stored_end = np.asarray(buffer.terminated, dtype=bool).reshape(-1)

    offline = _tuner(tiny_prior, task, relabel_task_states=True).offline
    assert len(offline) == int(inside.sum()) > 0
    assert bool((offline.obs[:, 0] > line).all())
    expected_done = (~next_inside | stored_end)[inside]  # rows keep the buffer's order
    assert np.array_equal(offline.not_done.numpy() == 0.0, expected_done)
    assert expected_done.any() and not expected_done.all()

    everything = _tuner(tiny_prior, task).offline  # off by default: every row, as stored
    assert len(everything) == len(buffer)
    assert np.array_equal(everything.not_done.numpy(), 1.0 - stored_end.astype(np.float32))

    nowhere = dataclasses.replace(task, task_states=lambda obs: np.zeros(len(obs), bool))
    with pytest.raises(ForgeError, match="starts in a state this task's episodes can be in.*relabel_task_states=false"):
        _tuner(tiny_prior, nowhere, relabel_task_states=True)
    one_answer = dataclasses.replace(task, task_states=lambda obs: True)
    with pytest.raises(ForgeError, match="one boolean per observation row, 2000 here; it returned shape \\(\\)"):
        _tuner(tiny_prior, one_answer, relabel_task_states=True)


def test_the_humanoid_runs_only_inside_gymnasiums_healthy_heights():
    rows = np.zeros((6, 376))
    rows[:, 0] = [0.3, 1.0, 1.01, 1.4, 1.99, 2.0]
    assert humanoid_upright(rows).tolist() == [False, False, True, True, True, False]
    assert get_task("humanoid-locomotion").task_states is humanoid_upright
    assert get_task("humanoid-standup").task_states is None  # its episodes begin on the floor
    assert get_task("cheetah-run").task_states is None


def test_the_skill_fit_is_also_scored_on_the_tasks_own_states():
    """Rows inside follow r = phi.z_true exactly, rows outside are a constant the centred features miss:
    the fit over every row explains little, a fit on the inside rows everything, and the skill in use
    (fitted over every row) lies between them on the inside rows, computed here by hand."""
    from forge.adapt.skill import fit_skill, skill_r2, task_state_fit

    gen = torch.Generator().manual_seed(0)
    phi = torch.randn(400, 4, generator=gen, dtype=torch.float64)
    inside = torch.arange(400) < 100
    z_true = torch.tensor([1.0, -2.0, 0.5, 0.0], dtype=torch.float64)
    r = torch.where(inside, phi @ z_true, torch.full((400,), 3.0, dtype=torch.float64))
    fit = fit_skill(phi, r, 1e-9)
    seen = task_state_fit(fit, phi, r, inside, 1e-9)
    assert seen["task_rows"] == 100
    assert seen["r2_task_fit"] == pytest.approx(1.0, abs=1e-9)
    pred = phi[inside] @ fit.z.double()
    by_hand = 1.0 - float(((r[inside] - pred) ** 2).sum() / ((r[inside] - r[inside].mean()) ** 2).sum())
    assert seen["r2_task_states"] == pytest.approx(by_hand, rel=1e-9)
    assert fit.r2 < seen["r2_task_states"] < 0.99
    assert skill_r2(fit, phi, r) == pytest.approx(fit.r2, abs=1e-9)  # over the rows it was fitted on: its own R^2
    assert skill_r2(fit, phi[:1], r[:1]) is None  # one row has no variance to explain
    nothing = task_state_fit(fit, phi, r, torch.zeros(400, dtype=torch.bool), 1e-9)
    assert nothing == {"task_rows": 0, "r2_task_states": None, "r2_task_fit": None}


def test_fine_tuning_reports_the_in_task_fit_only_for_a_task_that_names_its_states(tiny_prior):
    torch.set_num_threads(1)
    line = float(np.median(np.asarray(tiny_prior.buffer.observations)[:, 0]))
    task = dataclasses.replace(get_task("cheetah-run"), task_states=lambda obs: np.asarray(obs)[..., 0] > line)
    plain = _tuner(tiny_prior, get_task("cheetah-run"))
    assert plain.offline.in_task is None and "r2_task_states" not in plain.initial_fit
    marked = _tuner(tiny_prior, task)
    assert marked.initial_fit["task_rows"] == int(marked.offline.in_task.sum()) == len(marked.offline) // 2
    assert marked.initial_fit["r2"] == plain.initial_fit["r2"]  # the skill in use is fitted as before
    assert torch.equal(marked.fit.z, plain.fit.z) and torch.equal(marked.offline.reward, plain.offline.reward)
    only = _tuner(tiny_prior, task, relabel_task_states=True)  # fitted on those rows: one R^2, three ways
    assert only.initial_fit["r2_task_states"] == pytest.approx(only.initial_fit["r2"], abs=1e-6)
    assert only.initial_fit["r2_task_fit"] == pytest.approx(only.initial_fit["r2"], abs=1e-9)
    assert only.initial_fit["r2_task_fit"] == pytest.approx(marked.initial_fit["r2_task_fit"], abs=1e-6)
