"""Door progress counts only while the palm is on the handle, so the hand cannot swat the door open."""

import numpy as np


def compute_reward(palm_handle_delta: np.ndarray, door_pos: float, action: np.ndarray) -> tuple[float, dict[str, float]]:
    distance = np.sqrt(np.sum(np.square(palm_handle_delta), axis=-1))

    contact_temperature = 0.05
    near_handle = np.exp(-np.square(distance) / (2.0 * contact_temperature * contact_temperature))

    approach = -distance

    hinge_temperature = 0.5
    door_progress = near_handle * np.tanh(np.maximum(door_pos, 0.0) / hinge_temperature)

    effort = np.mean(np.square(action), axis=-1)

    approach_weight = 2.0
    progress_weight = 5.0
    effort_weight = 0.05

    reward = approach_weight * approach + progress_weight * door_progress - effort_weight * effort
    components = {"approach": approach, "near_handle": near_handle, "door_progress": door_progress, "effort": effort}
    return reward, components
