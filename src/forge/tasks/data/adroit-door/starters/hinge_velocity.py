"""Pay for moving the door: the hinge's angular velocity (joint_velocities[28]) while it is not yet open."""

import numpy as np


def compute_reward(
    palm_pos: np.ndarray, handle_pos: np.ndarray, door_hinge: float, joint_velocities: np.ndarray
) -> tuple[float, dict[str, float]]:
    distance = np.sqrt(np.sum(np.square(palm_pos - handle_pos), axis=-1))
    hinge_velocity = joint_velocities[..., 28]

    reach_temperature = 0.2
    reach = np.exp(-distance / reach_temperature)

    swing_temperature = 1.0
    swing = np.tanh(np.maximum(hinge_velocity, 0.0) / swing_temperature) * np.where(door_hinge < 1.35, 1.0, 0.0)

    angle = np.clip(door_hinge, 0.0, 1.6)

    reach_weight = 1.0
    swing_weight = 2.0
    angle_weight = 2.0

    reward = reach_weight * reach + swing_weight * swing + angle_weight * angle
    components = {"reach": reach, "swing": swing, "angle": angle}
    return reward, components
