"""Plain forward progress with an effort penalty: the simplest reward that makes a cheetah run."""

import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 8]
    effort = np.sum(np.square(action), axis=-1)

    speed_weight = 1.0
    effort_weight = 0.1

    reward = speed_weight * forward_velocity - effort_weight * effort
    components = {"forward_velocity": forward_velocity, "effort": effort}
    return reward, components
