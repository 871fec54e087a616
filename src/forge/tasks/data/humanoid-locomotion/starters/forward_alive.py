"""Forward velocity plus a constant bonus for every step still standing, minus actuator effort.

The episode ends as soon as the torso leaves 1-2 m, so the per-step bonus pays for not falling.
"""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 22]
    actuator_forces = observation[..., 275:292]

    alive = np.ones_like(forward_velocity)

    effort_temperature = 20000.0
    effort = 1.0 - np.exp(-np.sum(np.square(actuator_forces), axis=-1) / effort_temperature)

    speed_weight = 1.25
    alive_weight = 2.0
    effort_weight = 0.5

    reward = speed_weight * forward_velocity + alive_weight * alive - effort_weight * effort
    components = {"forward_velocity": forward_velocity, "alive": alive, "effort": effort}
    return reward, components
