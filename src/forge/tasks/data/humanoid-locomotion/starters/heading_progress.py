"""Progress along +x that counts only while the torso faces forward, with a stay-tall bonus."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    qw, qx, qy, qz = observation[..., 1], observation[..., 2], observation[..., 3], observation[..., 4]
    forward_velocity = observation[..., 22]

    facing_forward = 1.0 - 2.0 * (qy * qy + qz * qz)
    heading_temperature = 0.3
    heading = np.exp(-(1.0 - facing_forward) / heading_temperature)

    progress_temperature = 2.0
    progress = heading * np.tanh(np.maximum(forward_velocity, 0.0) / progress_temperature)

    tall_temperature = 0.1
    tall = np.exp(-np.square(np.maximum(1.3 - torso_height, 0.0)) / tall_temperature)

    backward = np.maximum(-forward_velocity, 0.0)

    progress_weight = 4.0
    tall_weight = 1.0
    backward_weight = 1.0

    reward = progress_weight * progress + tall_weight * tall - backward_weight * backward
    components = {"progress": progress, "heading": heading, "tall": tall, "backward": backward}
    return reward, components
