"""benchmarks/start_diagnosis.py: its returns, rotations and reach skills by hand, and the measurements on the shipped prior."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from helpers import load_benchmark
import torch


@pytest.fixture(scope="module")
def sd():
    return load_benchmark("start_diagnosis")


def test_discounted_returns_by_hand(sd):
    np.testing.assert_allclose(sd.discounted_returns(np.array([1.0, 2.0, 3.0]), 0.5), [2.75, 3.5, 3.0])
    assert sd.discounted_returns(np.array([]), 0.9).shape == (0,)


def test_a_rotation_turns_z_by_the_angle_and_keeps_its_length(sd):
    z = torch.tensor([3.0, 0.0, 4.0, 0.0], dtype=torch.float64)
    turned = sd.rotated(z, 30.0, torch.Generator().manual_seed(1))
    assert math.isclose(float(turned.norm()), 5.0, rel_tol=1e-9)
    assert math.isclose(float(turned @ z) / 25.0, math.cos(math.radians(30.0)), rel_tol=1e-9)


def test_the_reach_skills_are_z_star_then_turned_then_random_all_at_z_stars_length(sd):
    z = torch.tensor([3.0, 0.0, 4.0, 0.0, 0.0], dtype=torch.float64)
    candidates = sd.reach_candidates(z, [10.0, 45.0], 2, 3, torch.Generator().manual_seed(0))
    labels = [label for label, _ in candidates]
    assert labels == ["z*", "turned 10 deg #0", "turned 10 deg #1", "turned 45 deg #0", "turned 45 deg #1",
                      "random #0", "random #1", "random #2"]
    assert candidates[0][1] is z
    for label, skill in candidates:
        assert math.isclose(float(skill.norm()), 5.0, rel_tol=1e-9)
        if label.startswith("turned"):
            assert math.isclose(sd.degrees_between(skill, z), float(label.split()[1]), abs_tol=1e-6)
    assert len({tuple(skill.tolist()) for _, skill in candidates}) == len(candidates)
    assert sd.degrees_between(z, -z) == 180.0 and sd.degrees_between(z, z) == 0.0


def test_the_measurements_on_the_shipped_prior(sd, shipped_prior_dir, tmp_path):
    out = tmp_path / "diag.json"
    result = sd.main(["--task", "cheetah-run", "--reward", "forward_velocity", "--prior", str(shipped_prior_dir),
                      "--set", "relabel_size=5000", "--episodes", "1", "--rotations", "3", "--directions", "1",
                      "--evaluate-steps", "300", "--refit-steps", "300", "--set", "refit_every=150",
                      "--pushes", "0", "0.3", "--probe-seeds", "2", "--reach-random", "1", "--reach-angles", "30",
                      "--reach-directions", "1", "--reach-recheck", "1", "--reach-episodes", "1", "--reach-finetune", "200",
                      "--reach-seeds", "1", "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    (zero_shot,) = result["zero_shot"]["episodes"]
    assert zero_shot["length"] == 1000
    # policy evaluation leaves the start as it was: the unpushed policy after it is the zero-shot one
    unpushed, pushed = result["pushes"]
    assert unpushed["episodes"] == result["zero_shot"]["episodes"]
    assert pushed["episodes"][0]["return"] != zero_shot["return"]
    assert result["rotations"][0]["degrees"] == 3.0 and len(result["rotations"]) == 1
    refit = result["refit"]
    assert 0.0 < refit["degrees"] < 90.0 and math.isclose(math.cos(math.radians(refit["degrees"])), refit["cosine"],
                                                           abs_tol=1e-9)
    critic = result["critic"]
    assert critic["steps_compared"] == 1000 - sd.TRUNCATED_TAIL  # the cheetah's episode is truncated, not ended
    assert -1.0 <= critic["correlation"] <= 1.0
    reach = result["reach"]
    screened = reach["screened"]
    assert sorted(c["label"] for c in screened) == ["random #0", "turned 30 deg #0", "z*"]
    assert [c["fitness"] for c in screened] == sorted((c["fitness"] for c in screened), reverse=True)
    by_label = {c["label"]: c for c in screened}
    assert by_label["z*"]["fitness"] == result["zero_shot"]["fitness"]  # the same policy on the same episodes
    assert by_label["z*"]["degrees"] < 1e-3 and math.isclose(by_label["turned 30 deg #0"]["degrees"], 30.0, abs_tol=1e-3)
    best_other = next(c for c in screened if c["label"] != "z*")
    assert [c["label"] for c in reach["rechecked"]] == [best_other["label"], "z*"]
    assert reach["rechecked"][1]["screen_fitness"] == result["zero_shot"]["fitness"]
    assert reach["share_above_z_star"] == sum(c["fitness"] > by_label["z*"]["fitness"] for c in screened) / 2
    best = reach["best_rechecked"]
    assert best["fitness"] == max(c["fitness"] for c in reach["rechecked"])
    finetuned = reach["finetuned"]["starts"]
    assert list(finetuned) == (["z*"] if best["label"] == "z*" else ["z*", best["label"]])
    for label, start in finetuned.items():
        (row,) = start["seeds"]
        assert row["skill_held"] is (None if label == "z*" else True) and start["mean"] == row["fitness"]
    probes = result["probes"]  # the cheetah gets no probing keeper: a probe would be the whole episode
    assert probes["steps"] == 0 and probes["lengths"] == [1000, 1000]
    assert math.isclose(probes["std"], float(np.std(probes["scores"], ddof=1)))


def test_a_held_skill_survives_every_refit_and_drives_the_actor(sd, shipped_prior_dir):
    from forge.adapt import AdaptConfig
    from forge.adapt.reward_env import CandidateReward
    from forge.prior import SkillPrior
    from forge.rewards import RewardProgram
    from forge.tasks import get_task

    task = get_task("cheetah-run")
    reward = CandidateReward(task, RewardProgram.from_source((task.starter_dir / "forward_velocity.py").read_text(), task))
    config = AdaptConfig.from_preset("cpu", relabel_size=5000, refit_every=100)
    prior = SkillPrior.load(shipped_prior_dir)
    skill = sd.random_direction(torch.ones(prior.feature_dim), torch.Generator().manual_seed(3))
    tuner = sd.held_skill_tuner(prior, task, reward, config, skill, seed=0)
    weights_before = tuner.fit.z.clone()
    tuner.train(300)
    assert torch.equal(tuner.fit.z_hat, skill)
    assert not torch.equal(tuner.fit.z, weights_before)  # the reward's weights were refitted meanwhile
    # with a probing keeper (it holds the start at least) the copy it returns carries the held skill too
    probing = dataclasses.replace(config, keep_best_window=1, keep_best_probe_every=150, keep_best_probe_steps=50)
    keeping = sd.held_skill_tuner(prior, task, reward, probing, skill, seed=0)
    keeping.train(300)
    kept = keeping.keeper.choice()
    assert kept is not None and torch.equal(kept.state[2].z_hat, skill)
    obs = torch.zeros(task.obs_dim)
    with torch.no_grad():
        assert torch.equal(tuner.act(obs, noise=False), tuner.actor(obs[None], skill[None])[0])


def test_a_probe_is_scored_on_its_first_steps_from_each_seeds_start(sd):
    from forge.tasks import get_task
    from forge.tasks.rollout import run_episode

    task = get_task("cheetah-run")

    def still(obs):
        return np.zeros(6, dtype=np.float32)

    spread = sd.probe_spread(task, still, steps=40, seeds=3)
    env = task.make_env()
    by_hand = []
    for s in range(3):
        e = run_episode(task, env, still, seed=s)
        by_hand.append(float(np.mean(e.signals["x_velocity"][:40])))  # the cheetah's fitness: mean velocity
    assert spread["lengths"] == [40, 40, 40] and np.allclose(spread["scores"], by_hand)
    assert len(set(spread["scores"])) == 3  # three starts, three scores: the spread a margin is sized by
    assert math.isclose(spread["mean"], float(np.mean(by_hand))) and spread["std"] > 0


def test_a_missing_reward_is_a_clear_error(sd, shipped_prior_dir):
    with pytest.raises(SystemExit, match="name the reward"):
        sd.main(["--task", "cheetah-run", "--prior", str(shipped_prior_dir)])
