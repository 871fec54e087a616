"""Height progress with penalties for thrashing: fast joints and large torques cost more once risen."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    joint_speed = np.mean(np.square(observation[..., 28:45]), axis=-1)
    actuator_forces = observation[..., 275:292]

    progress_temperature = 0.5
    progress = np.tanh(np.maximum(torso_height - 0.1, 0.0) / progress_temperature)

    thrash_temperature = 50.0
    thrash = 1.0 - np.exp(-joint_speed / thrash_temperature)

    effort_temperature = 20000.0
    effort = 1.0 - np.exp(-np.sum(np.square(actuator_forces), axis=-1) / effort_temperature)

    risen = np.clip((torso_height - 0.4) / 0.6, 0.0, 1.0)

    progress_weight = 4.0
    thrash_weight = 1.0
    effort_weight = 0.5

    reward = progress_weight * progress - thrash_weight * risen * thrash - effort_weight * effort
    components = {"progress": progress, "thrash": thrash, "effort": effort}
    return reward, components
