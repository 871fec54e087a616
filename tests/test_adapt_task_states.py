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
