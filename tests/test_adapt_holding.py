"""The hold-a-pose judgement: on hand-made episodes, on real evaluation episodes, and in fine-tuning."""

from __future__ import annotations

import numpy as np
import pytest

from forge.adapt import AdaptConfig
from forge.errors import ConfigError
from forge.tasks import evaluate, get_task
from forge.tasks.holding import holds_pose

SCALE = np.array([1.0, 10.0])  # the second entry spreads ten times wider in the prior's buffer


def walk(steps: np.ndarray) -> np.ndarray:
    return np.cumsum(steps, axis=0)


def test_a_long_episode_that_ends_still_holds_a_pose_and_a_moving_or_short_one_does_not():
    jitter = np.random.default_rng(0).uniform(-0.2, 0.2, size=(150, 2)) * [1.0, 10.0]  # within 0.4 std
    still = jitter + [3.0, 5.0]
    assert holds_pose(still, SCALE, window=100, max_range=1.0)
    assert not holds_pose(still[:60], SCALE, window=100, max_range=1.0)  # a fall, not a pose
    moving = walk(np.tile([0.05, 0.0], (150, 1)))  # 5 std in the last 100 steps
    assert not holds_pose(moving, SCALE, window=100, max_range=1.0)
    # only the end counts: moving first, then still for the last 100 steps
    assert holds_pose(np.concatenate([moving, still]), SCALE, window=100, max_range=1.0)
    # the spread matters: 6 units on the wide entry are 0.6 std, on the narrow one 6 std
    assert holds_pose(np.c_[np.zeros(120), np.linspace(0, 6, 120)], SCALE, 100, 1.0)
    assert not holds_pose(np.c_[np.linspace(0, 6, 120), np.zeros(120)], SCALE, 100, 1.0)


def test_evaluation_reports_a_body_that_lies_still_and_not_one_that_moves():
    task = get_task("cheetah-run")
    scale = np.ones(task.obs_dim)
    limp = evaluate(task, lambda obs: np.zeros(task.act_dim, np.float32), episodes=1, pose_scale=scale)
    assert limp.held_pose == (True,) and limp.to_dict()["held_pose"] == [True]
    t = {"k": 0}

    def pump(obs):
        t["k"] += 1
        return np.full(task.act_dim, np.sin(t["k"] / 3.0), np.float32)

    assert evaluate(task, pump, episodes=1, pose_scale=scale).held_pose == (False,)
    assert evaluate(task, pump, episodes=1).held_pose == ()  # no yardstick, no judgement


def test_hold_settings_are_checked():
    assert (AdaptConfig().hold_window, AdaptConfig().hold_range) == (100, 1.0)
    with pytest.raises(ConfigError, match="adapt.hold_window must be at least 2"):
        AdaptConfig(hold_window=1)
    with pytest.raises(ConfigError, match="adapt.hold_range must be positive"):
        AdaptConfig(hold_range=0.0)


def test_a_pose_probe_starts_after_every_interval_and_ends_at_a_hold_or_after_two_windows():
    from forge.adapt.finetune import PoseProbe

    probe = PoseProbe(every=100, window=20)
    probe.episode_ended(step=60, ep_len=60)
    assert not probe.active  # the interval has not passed
    probe.episode_ended(step=150, ep_len=90)
    assert probe.active and probe.next_at == 200
    assert not probe.due_check(15) and not probe.due_check(25) and probe.due_check(30)
    probe.observe(step=170, ep_len=20, held=False)
    assert probe.active  # neither held nor two windows long yet
    probe.observe(step=180, ep_len=30, held=True)
    assert not probe.active and probe.records == [{"env_steps": 180, "held": True, "steps": 30}]
    probe.episode_ended(step=190, ep_len=40)
    assert not probe.active  # 190 < 200
    probe.episode_ended(step=450, ep_len=260)  # several intervals passed in one episode: one probe
    assert probe.active and probe.next_at == 500
    probe.observe(step=490, ep_len=40, held=False)  # two windows without a hold
    assert not probe.active and probe.records[-1] == {"env_steps": 490, "held": False, "steps": 40}
    probe.episode_ended(step=520, ep_len=70)
    probe.episode_ended(step=530, ep_len=10)  # a probe that ends with its episode (a fall) counts unheld
    assert probe.records[-1] == {"env_steps": 530, "held": False, "steps": 10} and not probe.active
    never = PoseProbe(every=0, window=20)
    never.episode_ended(step=10_000, ep_len=1000)
    assert not never.active and never.records == []
    with pytest.raises(ConfigError, match="adapt.pose_probe_every must be 0 or more"):
        AdaptConfig(pose_probe_every=-1)


def test_fine_tuning_acts_deterministically_during_a_probe_and_records_it(shipped_prior, monkeypatch):
    import torch

    from forge.adapt.finetune import SFFineTuner
    from forge.adapt.reward_env import CandidateReward
    from forge.rewards import RewardProgram

    torch.set_num_threads(1)
    task = get_task("cheetah-run")
    program = RewardProgram.from_source((task.starter_dir / "forward_velocity.py").read_text(), task)
    config = AdaptConfig.from_preset("cpu", pose_probe_every=500, hold_window=20, relabel_size=2000)
    tuner = SFFineTuner(shipped_prior, task, CandidateReward(task, program), config, seed=0)
    noisy: list[bool] = []
    act = tuner.act
    monkeypatch.setattr(tuner, "act", lambda obs, noise: (noisy.append(noise), act(obs, noise))[1])
    metrics = tuner.train(1200).metrics
    # the cheetah's episodes last 1000 steps: the probe is the second episode's start
    (record,) = metrics["pose_probes"]
    assert record["env_steps"] == 1000 + record["steps"] and 20 <= record["steps"] <= 40
    assert not any(noisy[1000 : 1000 + record["steps"]])
    assert all(noisy[:1000]) and all(noisy[1000 + record["steps"]:])


def test_the_designer_is_told_when_a_parents_policy_held_a_pose(tmp_path):
    from forge.designers import ParentInfo
    from forge.designers import prompts as P
    from forge.designers.prompts import load_prompts
    from forge.evolution.config import EvolutionConfig, RunConfig
    from forge.evolution.loop import Evolution, run_evolution
    from forge.io import atomic_write_json, read_json
    from forge.tasks.holding import describe_held_pose
    from forge.testing.synthetic import TRAINER, SyntheticDesigner

    from helpers import InProcessExecutor

    assert describe_held_pose([False, False]) == describe_held_pose([]) == ""
    assert describe_held_pose([True, True]).startswith("in every one of its evaluation episodes the body stopped moving")
    assert describe_held_pose([False, True, False]).startswith("in 1 of 3 of its evaluation episodes")
    task = get_task("cheetah-run")
    prompts = load_prompts(task)
    still = ParentInfo("p", "code", 0.01, "s: 1", behaviour=describe_held_pose([True, True]))
    shown = P.mutation_messages(task, prompts, still)[1]["content"]
    assert "How its policy behaved in evaluation: in every one of its evaluation episodes" in shown
    assert "held one still pose" not in P.mutation_messages(task, prompts, still, no_fitness=True)[1]["content"]
    assert "How its policy behaved" not in P.mutation_messages(task, prompts, ParentInfo("p", "code", 0.01))[1]["content"]

    config = RunConfig(task="cheetah-run", designer="synthetic", trainer=TRAINER,
                       evolution=EvolutionConfig(generations=1, population=2, islands=1, capacity=2, budget=100))
    run_evolution(config, tmp_path / "run", designer=SyntheticDesigner(), executor=InProcessExecutor())
    evolution = Evolution(config, tmp_path / "run", designer=SyntheticDesigner(), executor=InProcessExecutor())
    first, second = evolution.store.finished_ids()[:2]
    path = evolution.store.ind(first) / "result.json"
    atomic_write_json(path, dict(read_json(path), evaluation=dict(read_json(path)["evaluation"], held_pose=[True, False])))
    assert evolution._parent(first, 0.5).behaviour == describe_held_pose([True, False])
    assert evolution._parent(second, 0.5).behaviour == ""  # a result from before the judgement existed: nothing
