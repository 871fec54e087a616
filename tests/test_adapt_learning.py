"""Learning, not just running (slow): on the shipped cheetah prior, fine-tuning from pi0/psi0 learns
to run within 5000 env steps and beats both fresh networks on the same features and SB3 SAC from
scratch at the same budget, on the task fitness and on two seeds (a learner that runs is not a
learner that learns; benchmarks/RESULTS.md has the curves over three seeds).
Run with `pytest -m slow tests/test_adapt_learning.py` (about 5 minutes on one core)."""

import pytest

from forge.adapt import AdaptConfig, train_candidate
from forge.adapt.finetune import SFFineTuner
from forge.adapt.reward_env import CandidateReward
from forge.prior import SkillPrior
from forge.quickstart import packaged_prior
from forge.rewards import RewardProgram
from forge.tasks import evaluate, get_task

pytestmark = pytest.mark.slow
BUDGET = 5000


def _fine_tuned(task, prior, program, start: str, seed: int) -> tuple[float, float]:
    tuner = SFFineTuner(prior, task, CandidateReward(task, program), AdaptConfig.from_preset("cpu", initial_policy=start), seed=seed)
    zero_shot = evaluate(task, tuner.policy(), 1).fitness
    tuner.train(BUDGET)
    return zero_shot, evaluate(task, tuner.policy(), 2).fitness


@pytest.mark.parametrize("seed", [0, 1])
def test_prior_start_beats_fresh_networks_and_sac_from_scratch(seed):
    import torch

    torch.set_num_threads(1)
    task = get_task("cheetah-run")
    prior = SkillPrior.load(packaged_prior())
    source = (task.starter_dir / "forward_velocity.py").read_text()
    program = RewardProgram.from_source(source, task)
    assert AdaptConfig.from_preset("cpu").initial_policy == "prior"  # the paper's rule is the default start
    zero_shot, from_prior = _fine_tuned(task, prior, program, "prior", seed)
    _, fresh = _fine_tuned(task, prior, program, "fresh", seed)
    sac = train_candidate(task, source, None, BUDGET, AdaptConfig.from_preset("cpu", eval_episodes=2), learner="sb3-sac", seed=seed)
    assert sac.ok, sac.error
    assert from_prior >= 1.0, (zero_shot, from_prior)  # it runs: fine-tuning did the work, not the zero-shot policy
    assert from_prior > zero_shot + 0.5, (zero_shot, from_prior)
    # SB3 SAC is still at 0 m/s after 5K steps; fresh networks on the same phi sometimes run already
    # (0.0-1.7 m/s over the study's seeds, against 2.4-2.8 for pi0/psi0), so they are beaten, not by a margin
    assert from_prior > sac.fitness + 0.3, (from_prior, sac.fitness)
    assert from_prior > fresh, (from_prior, fresh)
