"""Reward height and upward speed directly, the way the stock standup task does, with an effort cost."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    vertical_velocity = observation[..., 24]
    actuator_forces = observation[..., 275:292]

    rising = np.maximum(vertical_velocity, 0.0)
    effort = np.sum(np.square(actuator_forces), axis=-1)

    height_weight = 2.0
    rising_weight = 1.0
    effort_weight = 0.00002

    reward = height_weight * torso_height + rising_weight * rising - effort_weight * effort
    components = {"torso_height": torso_height, "rising": rising, "effort": effort}
    return reward, components
