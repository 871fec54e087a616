"""Fine-tuning from the pretrained π0/ψ0 under a reward that is exactly linear in φ̃ (docs/adapt.md).

For r = φ̃(s')ᵀw the successor-feature value ψᵀw is exact, so this checks the fine-tuner itself,
independent of how well the features express a hand-written reward: starting from the shipped
cheetah prior's zero-shot policy π(·, ẑ), a short seeded budget must raise the policy's return under
that same reward. w is the least-squares "shadow" of the forward velocity on φ̃.
"""

import numpy as np
import pytest
import torch

from forge.adapt import AdaptConfig
from forge.adapt.feature_reward import LinearFeatureReward
from forge.adapt.finetune import SFFineTuner, starting_point
from forge.errors import ConfigError, ForgeError
from forge.tasks import get_task
from forge.tasks.rollout import rollout


@pytest.fixture(scope="module")
def prior(shipped_prior):
    return shipped_prior


def mean_linear_reward(task, policy, reward: LinearFeatureReward) -> float:
    return reward.episode_mean(rollout(task, policy, 1, seed=10_000)[0])


def test_linear_shadow_is_fitted_exactly_and_checks_its_input(prior):
    velocity = np.asarray(prior.buffer.next_observations)[:, 8]
    reward, r2 = LinearFeatureReward.shadow_of(prior, velocity)
    assert 0.2 < r2 < 1.0  # forward velocity is only partly a linear function of this prior's features
    shadow = reward.rewards(np.asarray(prior.buffer.next_observations[:100]))
    batch, _ = reward.batch_reward({"observation": np.asarray(prior.buffer.next_observations[:100])})
    np.testing.assert_allclose(batch, shadow, rtol=1e-5)
    # refitting the shadow on itself is exact: it lies in the features' span
    again, r2_again = LinearFeatureReward.shadow_of(prior, reward.rewards(np.asarray(prior.buffer.next_observations)))
    assert r2_again > 0.999
    torch.testing.assert_close(again.weights, reward.weights, rtol=1e-3, atol=1e-4)
    with pytest.raises(ForgeError, match="values for a buffer"):
        LinearFeatureReward.shadow_of(prior, velocity[:10])
    with pytest.raises(ForgeError, match="observation"):
        reward.batch_reward({"action": np.zeros((3, 6))})


def gains_under_the_linear_shadow(prior, seeds: tuple[int, ...]) -> list[float]:
    """The rise of the linear reward's return over 5000 fine-tuning steps from pi0/psi0, per seed."""
    torch.set_num_threads(1)
    task = get_task("cheetah-run")
    reward, _ = LinearFeatureReward.shadow_of(prior, np.asarray(prior.buffer.next_observations)[:, 8])
    # from pi0/psi0, with the settings this was measured with: TD3's actor delay at batch 256. The cpu
    # preset now updates the actor at every step on batches of 128; with it seed 1's return rose by
    # only 0.43 in 5000 steps (seed 0: 2.19), recorded in benchmarks/RESULTS.md.
    config = AdaptConfig.from_preset("cpu", actor_delay=2, batch_size=256)
    gains = []
    for seed in seeds:
        tuner = SFFineTuner(prior, task, reward, config, seed=seed)
        assert tuner.fit.r2 > 0.999  # skill inference recovers the reward exactly
        assert tuner.start == "prior"
        torch.testing.assert_close(tuner.fit.z, reward.weights, rtol=1e-3, atol=1e-4)
        zero_shot = mean_linear_reward(task, tuner.policy(), reward)
        tuner.train(5000)
        gains.append(mean_linear_reward(task, tuner.policy(), reward) - zero_shot)
    return gains


# Measured on the shipped v2 prior with these settings (half of each batch offline): after 3000 steps
# the return has moved by -0.2 ... +0.05, after 5000 it has risen by 2.45 (seed 0) and 2.55 (seed 1).


def test_fine_tuning_from_pi0_raises_the_return_of_a_linear_reward(prior):
    (gain,) = gains_under_the_linear_shadow(prior, (0,))
    assert gain > 1.5, gain


@pytest.mark.slow
def test_fine_tuning_raises_the_linear_return_on_a_second_seed_too(prior):
    gains = gains_under_the_linear_shadow(prior, (0, 1))
    assert min(gains) > 1.0 and max(gains) > 1.5, gains


def test_auto_start_inherits_pi0_only_for_rewards_the_features_express():
    assert AdaptConfig.from_preset("cpu").initial_policy == "prior"  # the paper's rule is the default start
    auto = AdaptConfig.from_preset("cpu", initial_policy="auto")
    assert auto.prior_min_r2 == 0.8
    assert starting_point(auto, 0.26) == "fresh"
    assert starting_point(auto, 0.8) == "prior"
    assert starting_point(AdaptConfig.from_preset("cpu", initial_policy="auto", prior_min_r2=0.2), 0.26) == "prior"
    assert starting_point(AdaptConfig.from_preset("paper"), 0.0) == "prior"  # the paper's rule: always pi0
    assert starting_point(AdaptConfig.from_preset("cpu", initial_policy="fresh"), 1.0) == "fresh"
    with pytest.raises(ConfigError, match="initial_policy"):
        AdaptConfig.from_preset("cpu", initial_policy="best")
    with pytest.raises(ConfigError, match="prior_min_r2"):
        AdaptConfig.from_preset("cpu", prior_min_r2=1.5)
