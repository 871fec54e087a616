"""Opening progress with a cost on actuator forces and hand joint speed, for a gentle, direct motion."""

import numpy as np


def compute_reward(
    palm_handle_delta: np.ndarray, latch_pos: float, door_pos: float, door_open: float,
    joint_forces: np.ndarray, joint_velocities: np.ndarray,
) -> tuple[float, dict[str, float]]:
    distance = np.sqrt(np.sum(np.square(palm_handle_delta), axis=-1))

    reach_temperature = 0.15
    reach = np.exp(-distance / reach_temperature)

    unlatch_temperature = 0.5
    unlatch = np.tanh(np.maximum(latch_pos, 0.0) / unlatch_temperature)

    door_temperature = 0.7
    door = np.tanh(np.maximum(door_pos, 0.0) / door_temperature)

    open_bonus = np.maximum(door_open, 0.0)

    force_temperature = 50.0
    force_cost = 1.0 - np.exp(-np.mean(np.square(joint_forces), axis=-1) / force_temperature)

    speed_temperature = 10.0
    speed_cost = 1.0 - np.exp(-np.mean(np.square(joint_velocities[..., :28]), axis=-1) / speed_temperature)

    reach_weight = 1.0
    unlatch_weight = 1.0
    door_weight = 3.0
    bonus_weight = 2.0
    force_weight = 0.3
    speed_weight = 0.2

    reward = (
        reach_weight * reach
        + unlatch_weight * unlatch
        + door_weight * door
        + bonus_weight * open_bonus
        - force_weight * force_cost
        - speed_weight * speed_cost
    )
    components = {
        "reach": reach, "unlatch": unlatch, "door": door, "open_bonus": open_bonus,
        "force_cost": force_cost, "speed_cost": speed_cost,
    }
    return reward, components
