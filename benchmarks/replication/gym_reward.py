"""HalfCheetah-v5's own training reward, as a reward program: the human-designed reference.

Gymnasium rewards the cheetah with its forward velocity (weight 1.0) minus a control cost of
0.1 times the squared action norm; this program computes the same quantity from the same inputs.
"""

import numpy as np


def compute_reward(observation: np.ndarray, action: np.ndarray) -> tuple[float, dict[str, float]]:
    forward_reward = 1.0 * observation[..., 8]
    control_cost = 0.1 * np.sum(np.square(action), axis=-1)
    return forward_reward - control_cost, {"forward_reward": forward_reward, "control_cost": control_cost}
