"""Two phases blended by torso height: near the floor pay for rising, once high pay for posture.

In this model the torso's reference frame is the lying pose, so uprightness is 2 (w y - x z): about
0 on the back at the start and 1 when the head is straight above the torso.
"""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    torso_height = observation[..., 0]
    qw, qx, qy, qz = observation[..., 1], observation[..., 2], observation[..., 3], observation[..., 4]
    vertical_velocity = observation[..., 24]
    torso_spin = np.sum(np.square(observation[..., 25:28]), axis=-1)

    phase_temperature = 0.1
    standing_phase = 1.0 / (1.0 + np.exp(-(torso_height - 0.7) / phase_temperature))

    rise_temperature = 1.0
    rise = np.tanh(np.maximum(vertical_velocity, 0.0) / rise_temperature)

    uprightness = 2.0 * (qw * qy - qx * qz)
    posture_temperature = 0.3
    posture = np.exp(-(1.0 - uprightness) / posture_temperature)

    still_temperature = 4.0
    stillness = np.exp(-torso_spin / still_temperature)

    height_weight = 1.0
    rise_weight = 2.0
    posture_weight = 2.0
    stillness_weight = 1.0

    reward = (
        height_weight * torso_height
        + rise_weight * (1.0 - standing_phase) * rise
        + posture_weight * standing_phase * posture
        + stillness_weight * standing_phase * stillness
    )
    components = {
        "torso_height": torso_height,
        "rise": rise,
        "posture": posture,
        "stillness": stillness,
        "standing_phase": standing_phase,
    }
    return reward, components
