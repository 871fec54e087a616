"""The cpu preset on bodies that fall: tasks whose episodes can end on the body's own state get the
probing keeper of ``FALL_PROBING``; tasks that cannot fall, and every keeper the user sets, are left
exactly as they were."""

from __future__ import annotations

import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.config import FALL_PROBING
from forge.adapt.keep_best import ProbingKeepBest
from forge.tasks import get_task, gym_task

from test_adapt_keep_best import EPISODE, _short_cheetah, _tuner  # 50-step cheetah episodes, the cpu preset


def test_on_a_task_that_falls_the_cpu_preset_is_the_preset_with_probes_from_the_same_starts():
    preset = AdaptConfig.from_preset("cpu")
    falls = preset.for_task(_short_cheetah(ends_on_fall=True))
    assert falls == AdaptConfig.from_preset("cpu", **FALL_PROBING)
    assert (falls.keep_best_window, falls.keep_best_probe_every, falls.keep_best_probe_steps) == (1, 1000, 250)
    assert falls.keep_best_probe_same_starts and not falls.keep_best_probe_final
    assert preset.for_task(get_task("cheetah-run")) is preset  # the cheetah cannot fall: nothing changes
    assert preset.for_task(get_task("humanoid-locomotion")) == falls


@pytest.mark.parametrize("settings", [
    {"keep_best_window": 3},  # the user's own keeper, without probes
    {"keep_best_window": 2, "keep_best_probe_every": 500},
    {"pose_probe_every": 1000},  # pose probes and keeper probes exclude each other
    {"probe_on_falls": False},
])
def test_a_keeper_the_user_sets_or_turning_it_off_wins_over_the_preset(settings):
    config = AdaptConfig.from_preset("cpu", **settings)
    assert config.for_task(_short_cheetah(ends_on_fall=True)) is config


def test_the_paper_preset_and_the_plain_defaults_do_not_probe():
    for config in (AdaptConfig.from_preset("paper"), AdaptConfig()):
        assert not config.probe_on_falls and config.for_task(_short_cheetah(ends_on_fall=True)) is config


def test_the_fine_tuning_of_a_body_that_falls_probes_its_start_and_says_why(tiny_prior):
    torch.set_num_threads(1)
    tuner = _tuner(tiny_prior, _short_cheetah(ends_on_fall=True))
    assert tuner.cfg.keep_best_probe_same_starts and tuner.keeper_from_preset
    out = tuner.train(2 * EPISODE)
    assert isinstance(tuner.keeper, ProbingKeepBest)
    keep = out.metrics["keep_best"]
    assert keep["set_by"] == "probe_on_falls"
    assert [s["env_steps"] for s in keep["scores"]] == [0]  # the start copy, probed in the first episode

    plain = _tuner(tiny_prior, _short_cheetah(ends_on_fall=False))
    assert plain.cfg == AdaptConfig.from_preset("cpu", relabel_size=2000) and not plain.keeper_from_preset
    assert "keep_best" not in plain.train(2 * EPISODE).metrics and plain.keeper is None


def test_a_user_task_reads_whether_its_body_can_fall_from_the_env():
    def fitness(signals):
        return float(sum(signals["env_reward"]))

    assert gym_task("w", "Walker2d-v5", fitness, register_now=False).ends_on_fall
    assert not gym_task("w", "Walker2d-v5", fitness, register_now=False,
                        make_kwargs={"terminate_when_unhealthy": False}).ends_on_fall
    assert not gym_task("c", "HalfCheetah-v5", fitness, register_now=False).ends_on_fall
    assert gym_task("c", "HalfCheetah-v5", fitness, register_now=False, ends_on_fall=True).ends_on_fall
    assert gym_task("w", "Walker2d-v5", fitness, register_now=False).summary()["ends_on_fall"] is True
