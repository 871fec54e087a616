"""The built-in tasks (README "Tasks", docs/architecture.md) and their embodiments."""

from __future__ import annotations

import warnings
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from forge.tasks.fitness import door_fitness, first_success_step, locomotion_fitness, standup_fitness
from forge.tasks.spec import Embodiment, RewardInput, TaskSpec
from forge.tasks.wrappers import StandupWrapper, TerminateOnSuccess, standup_alive_bonus

DATA_ROOT = Path(str(resources.files("forge.tasks") / "data"))

HUMANOID_LAYOUT = {
    "torso_z": (0, 1),
    "torso_quat_wxyz": (1, 5),
    "joint_angles": (5, 22),
    "torso_linear_velocity": (22, 25),
    "torso_angular_velocity": (25, 28),
    "joint_velocities": (28, 45),
    "cinert": (45, 185),
    "cvel": (185, 269),
    "qfrc_actuator": (269, 292),
    "cfrc_ext": (292, 376),
}
CHEETAH_LAYOUT = {
    "rootz": (0, 1),
    "rooty_angle": (1, 2),
    "joint_angles": (2, 8),
    "root_x_velocity": (8, 9),
    "root_z_velocity": (9, 10),
    "root_angular_velocity": (10, 11),
    "joint_velocities": (11, 17),
}
ADROIT_LAYOUT = {
    "hand_qpos": (0, 27),
    "latch_pos": (27, 28),
    "door_pos": (28, 29),
    "palm_pos": (29, 32),
    "handle_pos": (32, 35),
    "palm_handle_delta": (35, 38),
    "door_open": (38, 39),
}


def _make(env_id: str, **kwargs: Any) -> gym.Env:
    # The v4 MuJoCo envs are kept for their 376-dim observation (the paper's); silence their
    # deprecation notice so every env build does not print it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(env_id, **kwargs)


def _observation_input(obs_dim: int, what: str) -> RewardInput:
    return RewardInput("observation", (obs_dim,), f"the {obs_dim}-dim observation after the step ({what})")


def _read_observation(env, obs, action, info) -> dict[str, np.ndarray]:
    return {"observation": np.asarray(obs, dtype=np.float32)}


def _read_observation_action(env, obs, action, info) -> dict[str, np.ndarray]:
    return {"observation": np.asarray(obs, dtype=np.float32), "action": np.asarray(action, dtype=np.float32)}


def _read_x_velocity(env, obs, action, info) -> dict[str, np.ndarray]:
    return {"x_velocity": np.float64(info["x_velocity"])}


def _locomotion_fitness(horizon: int | None):
    def fitness(signals: Mapping[str, np.ndarray]) -> float:
        return locomotion_fitness(signals["x_velocity"], horizon=horizon)

    return fitness


def _horizon(fitness_horizon: str, max_steps: int) -> int | None:
    if fitness_horizon not in ("episode", "full"):
        raise ValueError(f"fitness_horizon must be 'episode' or 'full', got {fitness_horizon!r}")
    return max_steps if fitness_horizon == "full" else None


# ---------------------------------------------------------------- humanoid


def make_humanoid_locomotion_env(render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    return _make("Humanoid-v4", render_mode=render_mode, **kwargs)


def make_humanoid_standup_env(
    render_mode: str | None = None, alive_bonus: bool = True, **kwargs: Any
) -> gym.Env:
    return StandupWrapper(_make("HumanoidStandup-v4", render_mode=render_mode, **kwargs), alive_bonus=alive_bonus)


def _read_standup_signals(env, obs, action, info) -> dict[str, np.ndarray]:
    return {"torso_z": np.float64(obs[0]), "quat_wxyz": np.asarray(obs[1:5], dtype=np.float64)}


STANDUP_HEAD_AXIS = (-1.0, 0.0, 0.0)
"""HumanoidStandup-v4 defines the body lying on its back: in the torso frame the head points along -x."""


def _standup_fitness(signals: Mapping[str, np.ndarray]) -> float:
    return standup_fitness(signals["torso_z"], signals["quat_wxyz"], head_axis=STANDUP_HEAD_AXIS)


def _standup_training_bonus(inputs: Mapping[str, np.ndarray]) -> np.ndarray:
    return standup_alive_bonus(np.asarray(inputs["observation"])[..., 0])


def make_humanoid_explore_env(episode_index: int, end_on_fall: bool = False) -> gym.Env:
    """Alternates upright starts with supine starts, so one buffer covers both locomotion and standup
    states. Upright episodes go on after a fall, so that the floor is explored too, unless
    ``end_on_fall``: then they end where ``humanoid-locomotion``'s do (torso outside 1-2 m)."""
    if episode_index % 2 == 0:
        return _make("Humanoid-v4", terminate_when_unhealthy=end_on_fall)
    return _make("HumanoidStandup-v4")


def make_humanoid_explore_env_ending_on_fall(episode_index: int) -> gym.Env:
    return make_humanoid_explore_env(episode_index, end_on_fall=True)


HUMANOID_HEALTHY_Z = (1.0, 2.0)
"""Gymnasium Humanoid's healthy torso heights (m): ``humanoid-locomotion`` ends outside them."""


def humanoid_upright(observations: np.ndarray) -> np.ndarray:
    """Rows whose torso height (the observation's first entry) is inside Gymnasium's healthy range: the
    only states a ``humanoid-locomotion`` episode can be in (its step ends one anywhere else)."""
    z = np.asarray(observations)[..., 0]
    low, high = HUMANOID_HEALTHY_Z
    return (z > low) & (z < high)


def humanoid_locomotion(fitness_horizon: str = "episode") -> TaskSpec:
    return TaskSpec(
        name="humanoid-locomotion",
        embodiment="humanoid",
        env_id="Humanoid-v4",
        obs_dim=376,
        act_dim=17,
        max_steps=1000,
        make_env=make_humanoid_locomotion_env,
        reward_inputs=(_observation_input(376, "humanoid layout, see the environment prompt"),),
        read_reward_inputs=_read_observation,
        signal_names=("x_velocity",),
        read_signals=_read_x_velocity,
        episode_fitness=_locomotion_fitness(_horizon(fitness_horizon, 1000)),
        fitness_description=(
            "mean forward (x) velocity in m/s over the steps taken"
            if fitness_horizon == "episode"
            else "sum of forward (x) velocity over 1000 steps, in m/s (an early fall counts as 0 m/s)"
        ),
        description="Run forward as fast as possible; the episode ends when the torso leaves 1-2 m.",
        data_dir=DATA_ROOT / "humanoid-locomotion",
        options={"fitness_horizon": fitness_horizon},
        ends_on_fall=True,
        task_states=humanoid_upright,
    )


def humanoid_standup(alive_bonus: bool = True) -> TaskSpec:
    return TaskSpec(
        name="humanoid-standup",
        embodiment="humanoid",
        env_id="HumanoidStandup-v4",
        obs_dim=376,
        act_dim=17,
        max_steps=1000,
        make_env=lambda render_mode=None, **kw: make_humanoid_standup_env(render_mode, alive_bonus, **kw),
        reward_inputs=(_observation_input(376, "humanoid layout, see the environment prompt"),),
        read_reward_inputs=_read_observation,
        signal_names=("torso_z", "quat_wxyz"),
        read_signals=_read_standup_signals,
        episode_fitness=_standup_fitness,
        fitness_description=(
            "H x U over the last 100 steps: H = clip(mean torso z / 1.4, 0, 1), U = clip(mean uprightness, 0, 1) "
            "with uprightness = 2(w*y - x*z) of the torso quaternion obs[1:5] (1 upright, 0 lying; this model's "
            "identity pose is supine)"
        ),
        description="Stand up from lying on the back and stay upright and balanced.",
        data_dir=DATA_ROOT / "humanoid-standup",
        training_bonus=_standup_training_bonus if alive_bonus else None,
        options={"alive_bonus": alive_bonus},
        ends_on_fall=True,  # having risen, falling back ends the episode (StandupWrapper)
    )


# ---------------------------------------------------------------- adroit

ADROIT_INPUTS = (
    RewardInput("hand_qpos", (27,), "hand joint angles: arm (3), wrist (2), fingers (22)"),
    RewardInput("latch_pos", (), "latch angle (rad)"),
    RewardInput("door_pos", (), "door hinge angle (rad); the door counts as open at >= 1.35"),
    RewardInput("door_hinge", (), "door hinge angle (rad), same value as door_pos"),
    RewardInput("palm_pos", (3,), "palm position in world coordinates (m)"),
    RewardInput("handle_pos", (3,), "door handle position in world coordinates (m)"),
    RewardInput("palm_handle_delta", (3,), "palm_pos - handle_pos (m)"),
    RewardInput("door_open", (), "+1 when the hinge angle exceeds 1.0 rad, else -1"),
    RewardInput("action", (28,), "the action just applied, in [-1, 1]"),
    RewardInput("joint_velocities", (30,), "generalised velocities of all 30 joints (qvel), from the simulator"),
    RewardInput("joint_forces", (28,), "actuator forces of the 28 actuators, from the simulator"),
)


def make_adroit_door_env(render_mode: str | None = None, max_steps: int = 400, **kwargs: Any) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = _make("AdroitHandDoor-v1", render_mode=render_mode, max_episode_steps=max_steps, **kwargs)
    return TerminateOnSuccess(env)


def _read_adroit_inputs(env, obs, action, info) -> dict[str, np.ndarray]:
    sim = env.unwrapped
    data = sim.data
    qpos = data.qpos.ravel()
    hinge = float(qpos[sim.door_hinge_addrs].reshape(-1)[0])
    palm = np.array(data.site_xpos[sim.grasp_site_id], dtype=np.float32)
    handle = np.array(data.site_xpos[sim.handle_site_id], dtype=np.float32)
    return {
        "hand_qpos": np.asarray(qpos[1:-2], dtype=np.float32),
        "latch_pos": np.float32(qpos[-1]),
        "door_pos": np.float32(hinge),
        "door_hinge": np.float32(hinge),
        "palm_pos": palm,
        "handle_pos": handle,
        "palm_handle_delta": palm - handle,
        "door_open": np.float32(1.0 if hinge > 1.0 else -1.0),
        "action": np.asarray(action, dtype=np.float32),
        "joint_velocities": np.array(data.qvel, dtype=np.float32),
        "joint_forces": np.array(data.actuator_force, dtype=np.float32),
    }


def _read_door_hinge(env, obs, action, info) -> dict[str, np.ndarray]:
    sim = env.unwrapped
    return {"door_hinge": np.float64(sim.data.qpos[sim.door_hinge_addrs].reshape(-1)[0])}


def _door_fitness(signals: Mapping[str, np.ndarray]) -> float:
    return door_fitness(first_success_step(signals["door_hinge"]))


def adroit_door() -> TaskSpec:
    return TaskSpec(
        name="adroit-door",
        embodiment="adroit",
        env_id="AdroitHandDoor-v1",
        obs_dim=39,
        act_dim=28,
        max_steps=400,
        make_env=make_adroit_door_env,
        reward_inputs=ADROIT_INPUTS,
        read_reward_inputs=_read_adroit_inputs,
        signal_names=("door_hinge",),
        read_signals=_read_door_hinge,
        episode_fitness=_door_fitness,
        fitness_description="-steps/700 + 75/70 if the hinge reaches 1.35 rad at step `steps`, else 0",
        description="Undo the latch and swing the door open with a 28-DoF hand; success ends the episode.",
        data_dir=DATA_ROOT / "adroit-door",
    )


# ---------------------------------------------------------------- cheetah


def cheetah_upside_down(obs: np.ndarray) -> bool:
    """The torso is pitched past 90 degrees: a HalfCheetah on its back rarely rights itself."""
    return bool(np.cos(obs[1]) < 0.0)


def make_cheetah_env(render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    return _make("HalfCheetah-v5", render_mode=render_mode, **kwargs)


def cheetah_run(fitness_horizon: str = "episode") -> TaskSpec:
    return TaskSpec(
        name="cheetah-run",
        embodiment="cheetah",
        env_id="HalfCheetah-v5",
        obs_dim=17,
        act_dim=6,
        max_steps=1000,
        make_env=make_cheetah_env,
        reward_inputs=(
            _observation_input(17, "obs[8] is the forward velocity of the torso"),
            RewardInput("action", (6,), "the action just applied, in [-1, 1]"),
        ),
        read_reward_inputs=_read_observation_action,
        signal_names=("x_velocity",),
        read_signals=_read_x_velocity,
        episode_fitness=_locomotion_fitness(_horizon(fitness_horizon, 1000)),
        fitness_description="mean forward (x) velocity in m/s",
        description="Run forward as fast as possible (a 2-D cheetah; episodes never end early).",
        data_dir=DATA_ROOT / "cheetah-run",
        options={"fitness_horizon": fitness_horizon},
    )


BUILTIN_TASKS = {
    "humanoid-locomotion": humanoid_locomotion,
    "humanoid-standup": humanoid_standup,
    "adroit-door": adroit_door,
    "cheetah-run": cheetah_run,
}

BUILTIN_EMBODIMENTS = {
    "humanoid": Embodiment("humanoid", 376, 17, make_humanoid_explore_env, HUMANOID_LAYOUT,
                           make_task_terminating_explore_env=make_humanoid_explore_env_ending_on_fall),
    "adroit": Embodiment("adroit", 39, 28, lambda i: make_adroit_door_env(), ADROIT_LAYOUT),
    "cheetah": Embodiment("cheetah", 17, 6, lambda i: make_cheetah_env(), CHEETAH_LAYOUT, explore_stuck=cheetah_upside_down),
}
