"""Forward velocity with style terms for a human-like gait: a calm torso and moderate joint speeds."""

import numpy as np


def compute_reward(observation: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_velocity = observation[..., 22]
    torso_spin = np.sum(np.square(observation[..., 25:28]), axis=-1)
    joint_speed = np.mean(np.square(observation[..., 28:45]), axis=-1)

    calm_temperature = 5.0
    calm_torso = np.exp(-torso_spin / calm_temperature)

    joint_temperature = 25.0
    smooth_joints = np.exp(-joint_speed / joint_temperature)

    speed_weight = 1.5
    calm_weight = 1.0
    smooth_weight = 0.5
    alive_bonus = 1.0

    reward = speed_weight * forward_velocity + calm_weight * calm_torso + smooth_weight * smooth_joints + alive_bonus
    components = {"forward_velocity": forward_velocity, "calm_torso": calm_torso, "smooth_joints": smooth_joints}
    return reward, components
