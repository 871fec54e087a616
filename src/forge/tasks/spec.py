"""The task and embodiment descriptions every other package builds on.

A :class:`TaskSpec` says how to build the environment, which variables a reward program may read
(and how to read them from the simulator after each step), which per-step signals the fitness needs
and how to score an episode from them. An :class:`Embodiment` groups the tasks that share one skill
prior: one body, one observation layout, one exploration environment.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

StepReader = Callable[[gym.Env, np.ndarray, np.ndarray, Mapping[str, Any]], dict[str, np.ndarray]]
"""(env, observation after the step, action, info) -> named arrays for this one step."""


@dataclass(frozen=True)
class RewardInput:
    """One variable a reward program may take as an argument."""

    name: str
    shape: tuple[int, ...]
    description: str

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.shape else 1


@dataclass(frozen=True)
class TaskSpec:
    """Everything FORGE needs to know about one task.

    ``read_reward_inputs`` and ``read_signals`` are called after every env step with the env (so they
    may read the simulator), the new observation, the action and the step's info dict. Reward inputs
    are what reward programs see; they are stored in buffers so offline relabeling sees exactly what
    online training saw. Signals feed ``episode_fitness`` only and are never shown to a reward.
    """

    name: str
    embodiment: str
    env_id: str
    obs_dim: int
    act_dim: int
    max_steps: int
    make_env: Callable[..., gym.Env]
    reward_inputs: tuple[RewardInput, ...]
    read_reward_inputs: StepReader
    signal_names: tuple[str, ...]
    read_signals: StepReader
    episode_fitness: Callable[[Mapping[str, np.ndarray]], float]
    fitness_description: str
    description: str = ""
    eval_episodes: int = 5
    data_dir: Path | None = None
    training_bonus: Callable[[Mapping[str, np.ndarray]], np.ndarray] | None = None
    """Optional env-level reward added to every designer reward during training (batched over rows)."""
    options: Mapping[str, Any] = field(default_factory=dict)
    ends_on_fall: bool = False
    """Whether an episode can end before ``max_steps`` because of the body's own state (a fall, the
    torso leaving a healthy range), not only by the time limit. The ``cpu`` fine-tuning preset ranks
    copies of the networks by deterministic probes on such tasks (``AdaptConfig.probe_on_falls``)."""
    task_states: Callable[[np.ndarray], np.ndarray] | None = None
    """Which observations (rows of a batch) an episode of this task can be in, as booleans, for a task
    whose body's prior covers more: the humanoid's buffer holds the supine and fallen states its standup
    task needs, and ``humanoid-locomotion`` ends as soon as the torso is below 1 m. Fine-tuning reports
    the skill fit over the prior rows that start inside, and with ``AdaptConfig.relabel_task_states``
    relabels only those and counts a row that leaves as the end of an episode. None: every state is
    one the task can be in."""

    @property
    def reward_input_names(self) -> tuple[str, ...]:
        return tuple(spec.name for spec in self.reward_inputs)

    def reward_input(self, name: str) -> RewardInput:
        for spec in self.reward_inputs:
            if spec.name == name:
                return spec
        raise KeyError(f"task {self.name!r} has no reward input {name!r}; it has {self.reward_input_names}")

    def fitness(self, signals: Mapping[str, np.ndarray]) -> float:
        """Fitness of one episode from its stacked per-step signals."""
        return float(self.episode_fitness(signals))

    @property
    def prompt_dir(self) -> Path | None:
        return None if self.data_dir is None else self.data_dir / "prompts"

    @property
    def starter_dir(self) -> Path | None:
        return None if self.data_dir is None else self.data_dir / "starters"

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description (what ``forge tasks --json`` prints)."""
        return {
            "name": self.name,
            "env_id": self.env_id,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "max_steps": self.max_steps,
            "embodiment": self.embodiment,
            "reward_inputs": list(self.reward_input_names),
            "reward_input_shapes": {s.name: list(s.shape) for s in self.reward_inputs},
            "fitness": self.fitness_description,
            "eval_episodes": self.eval_episodes,
            "ends_on_fall": self.ends_on_fall,
        }


@dataclass(frozen=True)
class Embodiment:
    """A body shared by several tasks; one skill prior is pretrained per embodiment.

    ``make_explore_env(episode_index)`` returns the environment the exploration agent uses for that
    episode, so an embodiment can alternate start conditions (e.g. upright and supine humanoid) and
    cover the states all of its tasks need.
    """

    name: str
    obs_dim: int
    act_dim: int
    make_explore_env: Callable[[int], gym.Env]
    observation_layout: Mapping[str, tuple[int, int]]
    """Named slices of the observation vector, ``name -> (start, stop)``; recorded in prior manifests."""
    explore_stuck: Callable[[np.ndarray], bool] | None = None
    """True for an observation exploration cannot usefully go on from (an upside-down cheetah stays
    upside down for the rest of its episode); with the prior setting ``explore.truncate_stuck`` such
    an exploration episode is cut there and a new one starts."""
    make_task_terminating_explore_env: Callable[[int], gym.Env] | None = None
    """Like ``make_explore_env``, with the episode ending wherever the body's tasks end theirs (the
    humanoid's upright starts end when the torso leaves Gymnasium's healthy range, as
    ``humanoid-locomotion`` does), used under the prior setting ``explore.task_termination=1``. None:
    ``make_explore_env``'s envs already end as the tasks do, or the body has no such end."""
