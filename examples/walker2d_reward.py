import numpy as np


def compute_reward(observation, action):
    # Gymnasium Walker2d-v5's own reward: forward velocity, 1 per step while healthy, a small effort cost
    forward = observation[..., 8]
    height, angle = observation[..., 0], observation[..., 1]
    healthy = ((height > 0.8) & (height < 2.0) & (np.abs(angle) < 1.0)).astype(np.float64)
    effort = 0.001 * np.sum(np.square(action), axis=-1)
    return forward + healthy - effort, {"forward": forward, "healthy": healthy, "effort": effort}
