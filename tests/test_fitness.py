"""Fitness formulas on hand-computed episodes."""

import numpy as np
import pytest

from forge.tasks.fitness import door_fitness, first_success_step, locomotion_fitness, standup_fitness


def test_locomotion_mean_over_steps_taken():
    assert locomotion_fitness(np.array([1.0, 2.0, 3.0])) == pytest.approx(2.0)
    assert locomotion_fitness(np.array([])) == 0.0


def test_locomotion_full_horizon_penalises_early_end():
    # 3 steps of 2 m/s then a fall: 6 m over a 1000-step horizon.
    assert locomotion_fitness(np.full(3, 2.0), horizon=1000) == pytest.approx(0.006)
    # a horizon shorter than the episode never inflates the mean
    assert locomotion_fitness(np.full(10, 1.0), horizon=5) == pytest.approx(1.0)


def test_standup_lying_flat_scores_zero():
    # supine: z 0.2, torso rotated 90 degrees about x -> q = [cos45, sin45, 0, 0], up-vector z = 0
    q = np.tile([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0], (50, 1))
    assert standup_fitness(np.full(50, 0.2), q) == pytest.approx(0.0, abs=1e-12)


def test_standup_upright_and_window():
    q_up = np.tile([1.0, 0.0, 0.0, 0.0], (300, 1))
    z = np.concatenate([np.full(200, 0.1), np.full(100, 1.26)])
    # only the last 100 steps count: H = 1.26 / 1.4 = 0.9, U = 1
    assert standup_fitness(z, q_up) == pytest.approx(0.9)
    # a tilted torso: qx = 0.3 -> u = 1 - 2 * 0.09 = 0.82
    q_tilt = np.tile([np.sqrt(1 - 0.09), 0.3, 0.0, 0.0], (100, 1))
    assert standup_fitness(np.full(100, 1.4), q_tilt) == pytest.approx(0.82)
    # taller than standing height clips H at 1; fewer steps than the window uses them all
    assert standup_fitness(np.array([2.0, 2.0]), q_up[:2]) == pytest.approx(1.0)
    assert standup_fitness(np.array([0.7, 1.4]), q_up[:2], window=100) == pytest.approx(0.75)


def test_standup_shape_mismatch_is_an_error():
    with pytest.raises(ValueError):
        standup_fitness(np.ones(3), np.ones((2, 4)))


def test_door_fitness():
    assert door_fitness(None) == 0.0
    assert door_fitness(1) == pytest.approx(-1 / 700 + 75 / 70)
    assert door_fitness(400) == pytest.approx(-400 / 700 + 75 / 70)
    assert door_fitness(50) == pytest.approx(1.0)  # 75/70 - 50/700 = 1
    with pytest.raises(ValueError):
        door_fitness(0)


def test_first_success_step_is_one_based():
    assert first_success_step(np.array([0.1, 1.2, 1.35, 1.5])) == 3
    assert first_success_step(np.array([0.1, 1.2])) is None


def test_uprightness_for_both_humanoid_models():
    from forge.tasks.fitness import torso_uprightness

    identity = np.array([[1.0, 0.0, 0.0, 0.0]])
    about_y = np.array([[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]])  # +90 degrees about y
    # Humanoid-v4: head along body +z; identity is upright
    assert torso_uprightness(identity) == pytest.approx([1.0])
    assert torso_uprightness(about_y) == pytest.approx([0.0], abs=1e-12)
    # HumanoidStandup-v4: head along body -x; identity is supine, +90 degrees about y is upright
    assert torso_uprightness(identity, (-1.0, 0.0, 0.0)) == pytest.approx([0.0])
    assert torso_uprightness(about_y, (-1.0, 0.0, 0.0)) == pytest.approx([1.0])


def test_standup_task_scores_the_supine_start_near_zero_and_upright_high():
    from forge.tasks import get_task

    task = get_task("humanoid-standup")
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    supine = {"torso_z": np.full(10, obs[0]), "quat_wxyz": np.tile(obs[1:5], (10, 1))}
    assert task.fitness(supine) < 0.02
    upright = {"torso_z": np.full(10, 1.3), "quat_wxyz": np.tile([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0], (10, 1))}
    assert task.fitness(upright) == pytest.approx(1.3 / 1.4)
    env.close()


def test_distance_travelled_counts_the_whole_horizon():
    from forge.tasks.fitness import X_POSITION_SIGNAL, distance_travelled

    # a dive: 0.4 m in 3 steps then the episode ends; a walk: 2.5 m over 6 steps
    assert distance_travelled({"x_position": np.array([0.0, 0.2, 0.4])}) == pytest.approx(0.4)
    assert distance_travelled({"x_position": np.array([1.0, 1.5, 2.0, 2.5, 3.0, 3.5])}) == pytest.approx(2.5)
    assert distance_travelled({"x_position": np.array([])}) == 0.0
    assert X_POSITION_SIGNAL["x_position"](None, None, None, {"x_position": 1.25}) == 1.25
