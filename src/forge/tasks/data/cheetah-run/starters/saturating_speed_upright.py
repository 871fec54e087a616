"""Speed that saturates near a sprint, plus a pitch term so the cheetah does not learn to run flipped."""

import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 8]
    pitch = observation[..., 1]

    speed_temperature = 4.0
    speed = 1.0 - np.exp(-np.maximum(forward_velocity, 0.0) / speed_temperature)

    upright_temperature = 0.5
    upright = np.exp(-np.square(pitch) / upright_temperature)

    effort = np.mean(np.square(action), axis=-1)

    speed_weight = 2.0
    upright_weight = 0.5
    effort_weight = 0.2

    reward = speed_weight * speed + upright_weight * upright - effort_weight * effort
    components = {"speed": speed, "upright": upright, "effort": effort}
    return reward, components
