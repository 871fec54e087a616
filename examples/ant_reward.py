import numpy as np


def compute_reward(observation, action):
    # Gymnasium Ant-v5's own reward: forward velocity, 1 per step while healthy, effort and contact costs
    forward = observation[..., 13]
    height = observation[..., 0]
    healthy = ((height >= 0.2) & (height <= 1.0)).astype(np.float64)
    effort = 0.5 * np.sum(np.square(action), axis=-1)
    contact = 5e-4 * np.sum(np.square(np.clip(observation[..., 27:105], -1.0, 1.0)), axis=-1)
    return forward + healthy - effort - contact, {"forward": forward, "healthy": healthy, "effort": effort, "contact": contact}
