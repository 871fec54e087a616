"""Forward velocity with a bonus for a smooth gait: low joint speeds and little body rocking."""

import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 8]
    vertical_velocity = observation[..., 9]
    pitch_rate = observation[..., 10]
    joint_speed = np.mean(np.square(observation[..., 11:17]), axis=-1)

    smoothness_temperature = 100.0
    smoothness = np.exp(-joint_speed / smoothness_temperature)

    steadiness_temperature = 4.0
    steadiness = np.exp(-(np.square(vertical_velocity) + np.square(pitch_rate)) / steadiness_temperature)

    speed_weight = 1.0
    smoothness_weight = 0.5
    steadiness_weight = 0.5

    reward = speed_weight * forward_velocity + smoothness_weight * smoothness + steadiness_weight * steadiness
    components = {"forward_velocity": forward_velocity, "smoothness": smoothness, "steadiness": steadiness}
    return reward, components
