"""A saturating speed term gated by good posture: tall torso, upright, not drifting sideways."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    qw, qx, qy, qz = observation[..., 1], observation[..., 2], observation[..., 3], observation[..., 4]
    forward_velocity = observation[..., 22]
    sideways_velocity = observation[..., 23]

    speed_temperature = 3.0
    speed = np.tanh(forward_velocity / speed_temperature)

    up_axis_z = 1.0 - 2.0 * (qx * qx + qy * qy)
    upright_temperature = 0.2
    upright = np.exp(-(1.0 - up_axis_z) / upright_temperature)

    height_temperature = 0.05
    height = np.exp(-np.square(torso_height - 1.35) / height_temperature)

    drift_temperature = 1.0
    drift = 1.0 - np.exp(-np.square(sideways_velocity) / drift_temperature)

    speed_weight = 3.0
    upright_weight = 1.0
    height_weight = 1.0
    drift_weight = 0.5

    reward = speed_weight * speed + upright_weight * upright + height_weight * height - drift_weight * drift
    components = {"speed": speed, "upright": upright, "height": height, "drift": drift}
    return reward, components
