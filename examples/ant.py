"""Gymnasium's Ant-v5 as a FORGE task, brought the way a user brings any body.

    forge --task-file examples/ant.py pretrain --embodiment ant --preset cpu --out priors/ant

Fitness is the distance the torso travelled along x over the whole evaluation episode, in metres
(an ant that flips ends early and keeps what it made). Reward programs read ``observation`` (105
numbers: torso height, its quaternion and eight joint angles, then 14 velocities with the torso's
forward velocity at index 13, then 78 contact forces) and ``action`` (8 torques).
examples/ant_reward.py is Gymnasium's own reward written as a reward program.

Under that reward a freely fine-tuned actor stops walking (its effort cost pays more for pushing less;
benchmarks/RESULTS.md). Keeping z* as first fitted and anchoring the actor to pi0 kept the
zero-shot walk on two priors (and improved it on one):

    forge --task-file examples/ant.py evolve --task ant-distance --prior priors/ant \
        --set adapt.refit_every=1000000 --set adapt.actor_anchor=4 ...

or let the prior carry them, chosen by a calibration (docs/adapt.md, "A body's own fine-tuning settings"):

    forge --task-file examples/ant.py calibrate priors/ant --task ant-distance --reward-file examples/ant_reward.py \
        --budget 10000 --eval-episodes 10 --out calibrations/ant --write
"""

from forge.tasks import gym_task
from forge.tasks.fitness import X_POSITION_SIGNAL, distance_travelled

TASK = gym_task(
    "ant-distance",
    "Ant-v5",
    distance_travelled,
    signals=X_POSITION_SIGNAL,
    fitness_description="metres the torso travelled along x over the episode (a flip ends it early)",
    description="A four-legged robot (Gymnasium Ant-v5) that should walk along +x; the episode ends when the "
                "torso leaves the height range 0.2-1.0 m.",
    embodiment="ant",
    # one deterministic episode of the same policy travels anywhere from -4 to 13 m (benchmarks/RESULTS.md,
    # "How noisy one Ant evaluation is"): two episodes would rank children mostly by luck
    eval_episodes=5,
)
