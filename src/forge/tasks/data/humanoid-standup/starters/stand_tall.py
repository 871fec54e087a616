"""A bell around standing height times uprightness, plus a dense height fraction so the floor is not flat."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    qw, qx, qy, qz = observation[..., 1], observation[..., 2], observation[..., 3], observation[..., 4]

    height_fraction = np.clip(torso_height / 1.4, 0.0, 1.0)

    standing_temperature = 0.08
    standing = np.exp(-np.square(torso_height - 1.4) / standing_temperature)

    uprightness = np.clip(2.0 * (qw * qy - qx * qz), 0.0, 1.0)
    upright_temperature = 0.25
    upright = np.exp(-(1.0 - uprightness) / upright_temperature)

    fraction_weight = 2.0
    standing_weight = 3.0

    reward = fraction_weight * height_fraction + standing_weight * standing * upright
    components = {"height_fraction": height_fraction, "standing": standing, "upright": upright}
    return reward, components
