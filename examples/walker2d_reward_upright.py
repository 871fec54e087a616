import numpy as np


def compute_reward(observation, action):
    # A second reward for the walker, as a designer might write one: speed (capped at 2 m/s) and an
    # upright torso are paid for, merely staying alive is not, and effort costs ten times Gymnasium's.
    forward = np.clip(observation[..., 8], -1.0, 2.0)
    height, angle = observation[..., 0], observation[..., 1]
    upright = np.exp(-np.square(angle) / 0.1) * (height > 0.8)
    effort = 0.01 * np.sum(np.square(action), axis=-1)
    return 2.0 * forward + 0.5 * upright - effort, {"forward": forward, "upright": upright, "effort": effort}
