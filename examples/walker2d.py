"""Gymnasium's Walker2d-v5 as a FORGE task, brought the way a user brings any body.

    forge --task-file examples/walker2d.py tasks
    forge --task-file examples/walker2d.py pretrain --embodiment walker2d --preset cpu --out priors/walker2d

Fitness is the distance the walker's torso travelled forward over the whole evaluation episode, in
metres: a body that dives forward and falls after a few steps scores the few centimetres it made,
never a high speed averaged over a short life. Reward programs read ``observation`` (17 numbers:
qpos without x — torso height, torso angle, six joint angles — then nine velocities, the torso's
forward velocity first, at index 8) and ``action`` (6 torques). examples/walker2d_reward.py is
Gymnasium's own reward written as a reward program.
"""

from forge.tasks import gym_task
from forge.tasks.fitness import X_POSITION_SIGNAL, distance_travelled

TASK = gym_task(
    "walker2d-distance",
    "Walker2d-v5",
    distance_travelled,
    signals=X_POSITION_SIGNAL,
    fitness_description="metres the torso travelled forward over the episode (falls end it early)",
    description="A planar biped (Gymnasium Walker2d-v5) that should walk forward without falling; the episode "
                "ends when the torso drops below 0.8 m or tilts more than 1 rad.",
    embodiment="walker2d",
    eval_episodes=2,
)
