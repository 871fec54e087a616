"""Reach the handle, undo the latch, swing the door: one term per stage plus a bonus once it is open."""

import numpy as np


def compute_reward(palm_handle_delta: np.ndarray, latch_pos: float, door_pos: float) -> tuple[float, dict[str, float]]:
    distance = np.sqrt(np.sum(np.square(palm_handle_delta), axis=-1))

    reach_temperature = 0.1
    reach = np.exp(-distance / reach_temperature)

    latch = np.clip(latch_pos / 1.0, 0.0, 1.0)
    opening = np.clip(door_pos / 1.35, 0.0, 1.0)
    opened = np.where(door_pos >= 1.35, 1.0, 0.0)

    reach_weight = 1.0
    latch_weight = 1.0
    opening_weight = 3.0
    opened_weight = 10.0

    reward = reach_weight * reach + latch_weight * latch + opening_weight * opening + opened_weight * opened
    components = {"reach": reach, "latch": latch, "opening": opening, "opened": opened}
    return reward, components
