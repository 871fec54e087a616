"""Action noise for exploring, white or coloured (``explore.noise_beta``, ``adapt.noise_beta``).

White noise (independent draws at every step, ``noise_beta=0``) jitters a body at the control rate: on
a body that must balance, the random-action phase and the explorer's Gaussian noise mostly shake it
until it falls. Coloured noise has power falling as 1/f^β over frequency f, so successive actions are
correlated (β=1 "pink", β=2 "red", a random walk): the same per-step spread, spent on slower, larger
movements that carry a limb somewhere. One sequence per action dimension is drawn for each episode
(``colorednoise``'s spectral method, from the explorer's own generator, so a resumed exploration draws
the same sequences), and read one step at a time. Exploration and the FORGE learner's fine-tuning
(``adapt.noise_beta``) both use it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from colorednoise import powerlaw_psd_gaussian

UNIFORM_STD = 1.0 / math.sqrt(3.0)
"""The standard deviation of uniform actions in [-1, 1]: coloured random actions keep that spread."""


def episode_length(env: Any) -> int:
    """How many steps an episode of ``env`` may last (its registered limit; 1000, MuJoCo's usual one,
    where it has none): the length of the coloured sequence drawn for it."""
    spec = getattr(env, "spec", None)
    return int(getattr(spec, "max_episode_steps", None) or 1000)


class EpisodeNoise:
    """Noise for one episode of exploration or fine-tuning, white (``beta=0``) or coloured (``beta>0``).

    Coloured draws have unit variance before scaling. Under ``beta=0`` every draw is the generator call
    the explorer always made (``rng.uniform`` for a random action, ``rng.normal`` for the policy's noise),
    so white-noise explorations are unchanged (the FORGE learner keeps torch's draws and makes none here).
    """

    def __init__(self, beta: float, act_dim: int, rng: np.random.Generator, length: int) -> None:
        self.beta, self.act_dim, self.rng, self.length = float(beta), int(act_dim), rng, max(int(length), 2)
        self.sequence: np.ndarray | None = None
        self.t = 0
        if self.beta > 0:
            self._draw()

    def _draw(self) -> None:
        # the spectral method needs at least two samples; an episode longer than its expected length
        # (a truncation the env did not announce) simply gets a fresh sequence
        self.sequence = powerlaw_psd_gaussian(self.beta, (self.act_dim, self.length), random_state=self.rng)
        self.t = 0

    def sample(self) -> np.ndarray:
        """The coloured sequence's next unit-variance draw, one per action dimension (``beta > 0``)."""
        if self.t >= self.length:
            self._draw()
        value = self.sequence[:, self.t]  # type: ignore[index]
        self.t += 1
        return value

    def random_action(self) -> np.ndarray:
        """A random action in [-1, 1]: uniform when white, else the coloured sequence at the uniform's
        spread, clipped to the bounds."""
        if self.beta == 0:
            return self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
        return np.clip(UNIFORM_STD * self.sample(), -1.0, 1.0).astype(np.float32)

    def perturb(self, unit: np.ndarray, std: float) -> np.ndarray:
        """``unit`` (the policy's action in [-1, 1]) plus noise of standard deviation ``std``, clipped."""
        noise = self.rng.normal(0.0, std, self.act_dim) if self.beta == 0 else std * self.sample()
        return np.clip(unit + noise, -1.0, 1.0).astype(np.float32)
