"""Track a high target speed: a dense bell-shaped term around the target plus a small linear push."""

import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 8]
    target_velocity = 10.0

    tracking_temperature = 20.0
    tracking = np.exp(-np.square(forward_velocity - target_velocity) / tracking_temperature)

    progress = np.clip(forward_velocity / target_velocity, -1.0, 1.0)

    effort_temperature = 3.0
    efficiency = np.exp(-np.sum(np.square(action), axis=-1) / effort_temperature)

    tracking_weight = 2.0
    progress_weight = 1.0
    efficiency_weight = 0.3

    reward = tracking_weight * tracking + progress_weight * progress + efficiency_weight * efficiency
    components = {"tracking": tracking, "progress": progress, "efficiency": efficiency}
    return reward, components
