"""The built-in tasks build headless with the documented shapes, and their wrappers behave as specified."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import forge.tasks as tasks
from forge.cli import build_app
from forge.errors import ForgeError
from forge.tasks.wrappers import standup_alive_bonus

EXPECTED = {
    "humanoid-locomotion": ("humanoid", 376, 17, 1000),
    "humanoid-standup": ("humanoid", 376, 17, 1000),
    "adroit-door": ("adroit", 39, 28, 400),
    "cheetah-run": ("cheetah", 17, 6, 1000),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_env_builds_with_documented_shapes(name):
    task = tasks.get_task(name)
    embodiment, obs_dim, act_dim, max_steps = EXPECTED[name]
    assert (task.embodiment, task.obs_dim, task.act_dim, task.max_steps) == EXPECTED[name]
    env = task.make_env()
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (obs_dim,)
        assert env.action_space.shape == (act_dim,)
        assert env.spec.max_episode_steps == max_steps
        action = env.action_space.sample()
        obs, *_rest, info = env.step(action)
        info = dict(info, env_reward=0.0)
        inputs = task.read_reward_inputs(env, obs, action, info)
        assert set(inputs) == set(task.reward_input_names)
        for spec in task.reward_inputs:
            assert np.shape(inputs[spec.name]) == spec.shape, spec.name
        signals = task.read_signals(env, obs, action, info)
        assert set(signals) == set(task.signal_names)
    finally:
        env.close()


def _set_torso_height(env, z: float) -> None:
    sim = env.unwrapped
    qpos, qvel = sim.data.qpos.copy(), np.zeros_like(sim.data.qvel)
    qpos[2] = z
    qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    sim.set_state(qpos, qvel)


def test_standup_starts_supine_and_terminates_after_falling_from_a_peak():
    task = tasks.get_task("humanoid-standup")
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    assert 0.05 < obs[0] < 0.25  # supine start
    zero = np.zeros(17, dtype=np.float32)
    # low heights never terminate: the peak has not passed 0.35 m
    obs, _, terminated, _, info = env.step(zero)
    assert not terminated and info["peak_torso_z"] < 0.35
    _set_torso_height(env, 0.9)
    obs, reward, terminated, _, info = env.step(zero)
    assert not terminated and info["peak_torso_z"] > 0.8
    peak = info["peak_torso_z"]
    _set_torso_height(env, peak - 0.1)  # within 0.2 m of the peak: keep going
    _, _, terminated, _, _ = env.step(zero)
    assert not terminated
    _set_torso_height(env, peak - 0.35)  # more than 0.2 m below the peak: fallen
    obs, _, terminated, _, info = env.step(zero)
    assert terminated and info["fell"]
    env.close()


def test_standup_alive_bonus_is_linear_in_height_and_added_to_the_env_reward():
    assert standup_alive_bonus(np.array([0.0, 0.2, 0.5, 0.8, 1.4])) == pytest.approx([0, 0, 2.5, 5, 5])
    on, off = tasks.get_task("humanoid-standup"), tasks.get_task("humanoid-standup", alive_bonus=False)
    rewards = []
    for task in (on, off):
        env = task.make_env()
        env.reset(seed=3)
        _set_torso_height(env, 0.5)
        obs, reward, _, _, info = env.step(np.zeros(17, dtype=np.float32))
        assert info["alive_bonus"] == pytest.approx(float(standup_alive_bonus(obs[0])))
        rewards.append((reward, info["alive_bonus"]))
        env.close()
    (r_on, bonus), (r_off, _) = rewards
    assert bonus > 0.5
    assert r_on - r_off == pytest.approx(bonus, rel=1e-6)
    # relabeling adds the same bonus from stored observations
    batch = {"observation": np.array([[0.5] + [0.0] * 375, [0.1] + [0.0] * 375])}
    assert on.training_bonus(batch) == pytest.approx([2.5, 0.0])
    assert off.training_bonus is None


def test_adroit_reads_hinge_and_terminates_on_success():
    task = tasks.get_task("adroit-door")
    env = task.make_env()
    env.reset(seed=0)
    sim = env.unwrapped
    qpos, qvel = sim.data.qpos.copy(), np.zeros_like(sim.data.qvel)
    qpos[sim.door_hinge_addrs] = 1.5
    sim.set_state(qpos, qvel)
    action = np.zeros(28, dtype=np.float32)
    obs, _, terminated, truncated, info = env.step(action)
    hinge = task.read_signals(env, obs, action, info)["door_hinge"]
    assert hinge == pytest.approx(obs[28], abs=1e-6)
    assert hinge >= 1.35 and terminated and not truncated and info["success"]
    inputs = task.read_reward_inputs(env, obs, action, info)
    assert inputs["door_pos"] == pytest.approx(hinge)
    assert inputs["door_open"] == 1.0
    assert np.allclose(inputs["palm_handle_delta"], obs[35:38], atol=1e-5)
    assert np.allclose(inputs["hand_qpos"], obs[:27], atol=1e-5)
    assert task.fitness({"door_hinge": np.array([0.2, 1.0, hinge])}) == pytest.approx(-3 / 700 + 75 / 70)
    env.close()


def test_adroit_runs_400_steps_when_the_door_stays_shut():
    task = tasks.get_task("adroit-door")
    (episode,) = tasks.rollout(task, lambda obs: np.zeros(28, dtype=np.float32), episodes=1)
    assert episode.length == 400 and episode.truncated and not episode.terminated
    assert task.fitness(episode.signals) == 0.0


def test_rollout_and_evaluate_on_cheetah_are_seeded():
    task = tasks.get_task("cheetah-run")
    policy = lambda obs: np.tanh(obs[:6])  # noqa: E731  (a deterministic policy)
    a = tasks.rollout(task, policy, episodes=1, seed=5)[0]
    b = tasks.rollout(task, policy, episodes=1, seed=5)[0]
    assert a.length == 1000 and a.observations.shape == (1001, 17)
    assert np.array_equal(a.observations, b.observations)
    assert a.reward_inputs["observation"].shape == (1000, 17)
    # obs[8] is the instantaneous root velocity; the fitness signal is the finite-difference velocity
    # over the step (what Gymnasium reports), so the two track each other closely but not exactly
    assert np.corrcoef(a.reward_inputs["observation"][:, 8], a.signals["x_velocity"])[0, 1] > 0.95
    result = tasks.evaluate(task, policy, episodes=2)
    assert result.fitness == pytest.approx(np.mean(result.episode_fitness))
    assert result.mean_length == 1000


def test_unknown_task_names_the_choices():
    with pytest.raises(ForgeError, match="cheetah-run"):
        tasks.get_task("cheetah-walk")


def test_user_task_registers_and_runs(tmp_path):
    spec = tasks.gym_task(
        "test-pendulum",
        "Pendulum-v1",
        fitness=lambda s: float(np.mean(s["env_reward"])),
        fitness_description="mean env reward",
    )
    try:
        assert tasks.get_task("test-pendulum") is spec
        assert tasks.get_embodiment("test-pendulum").obs_dim == 3
        result = tasks.evaluate(spec, lambda obs: np.zeros(1, dtype=np.float32), episodes=1)
        assert result.mean_length == 200
        assert result.fitness < 0  # pendulum rewards are negative
    finally:
        tasks.unregister("test-pendulum")


def test_task_file_via_cli(tmp_path):
    task_file = tmp_path / "my_task.py"
    task_file.write_text(
        "import numpy as np\n"
        "from forge.tasks import gym_task\n"
        "gym_task('file-mountaincar', 'MountainCarContinuous-v0',\n"
        "         fitness=lambda s: float(np.max(s['position'])),\n"
        "         signals={'position': lambda env, obs, action, info: obs[0]},\n"
        "         fitness_description='furthest position reached')\n"
    )
    runner = CliRunner()
    result = runner.invoke(build_app(), ["--task-file", str(task_file), "tasks", "--json"])
    assert result.exit_code == 0, result.output
    listed = {t["name"]: t for t in json.loads(result.stdout)}
    assert listed["file-mountaincar"]["obs_dim"] == 2
    assert listed["file-mountaincar"]["reward_inputs"] == ["observation", "action"]
    tasks.unregister("file-mountaincar")

    missing = runner.invoke(build_app(), ["--task-file", str(tmp_path / "nope.py"), "tasks"])
    assert missing.exit_code == 2
    assert "does not exist" in " ".join(missing.output.split())  # the console wraps after the long path


def test_cli_lists_the_four_tasks_with_their_dims():
    result = CliRunner().invoke(build_app(), ["tasks", "--json"])
    assert result.exit_code == 0, result.output
    listed = {t["name"]: t for t in json.loads(result.stdout)}
    for name, (embodiment, obs_dim, act_dim, max_steps) in EXPECTED.items():
        row = listed[name]
        assert (row["embodiment"], row["obs_dim"], row["act_dim"], row["max_steps"]) == (embodiment, obs_dim, act_dim, max_steps)
        assert {"name", "env_id", "reward_inputs"} <= set(row)


def test_cli_version_and_a_narrow_tasks_table_keep_identifiers_whole():
    import os
    import subprocess
    import sys

    env = dict(os.environ, COLUMNS="80")
    version = subprocess.run([sys.executable, "-m", "forge.cli", "--version"], capture_output=True, text=True, env=env)
    assert version.returncode == 0 and "forge 0." in version.stdout and "torch " in version.stdout
    assert "mujoco " in version.stdout and "ray " in version.stdout
    table = subprocess.run([sys.executable, "-m", "forge.cli", "tasks"], capture_output=True, text=True, env=env)
    assert table.returncode == 0, table.stderr
    assert max(len(line) for line in table.stdout.splitlines()) <= 80
    for ident in ("adroit-door", "AdroitHandDoor-v1", "humanoid-locomotion", "HumanoidStandup-v4", "376/17/1000"):
        assert ident in table.stdout
    assert "fitness: mean forward (x) velocity" in " ".join(table.stdout.split())


def test_re_registering_a_task_name_is_never_served_the_old_tasks_sampled_states():
    from forge.rewards import sample_reward_inputs

    def make(env_id, name="test-resampled"):
        return tasks.gym_task(name, env_id, fitness=lambda s: 0.0, fitness_description="none")

    try:
        first = sample_reward_inputs(make("Pendulum-v1"), 8)
        assert first["observation"].shape == (8, 3)
        tasks.unregister("test-resampled")
        again = sample_reward_inputs(tasks.gym_task("test-resampled", "MountainCarContinuous-v0",
                                                    fitness=lambda s: 0.0, fitness_description="none"), 8)
        assert again["observation"].shape == (8, 2)  # the new task's states, not the cached pendulum ones
    finally:
        tasks.unregister("test-resampled")


def test_loading_a_task_file_twice_returns_its_tasks_and_a_changed_file_replaces_them(tmp_path):
    task_file = tmp_path / "twice.py"
    source = ("import numpy as np\nfrom forge.tasks import gym_task\n"
              "gym_task('twice-mountaincar', 'MountainCarContinuous-v0', fitness=lambda s: float(np.max(s['position'])),\n"
              "         signals={'position': lambda env, obs, action, info: obs[0]}, fitness_description='{what}')\n")
    task_file.write_text(source.replace("{what}", "first"))
    try:
        first = tasks.load_task_file(task_file)
        again = tasks.load_task_file(task_file)  # a second run in the same process
        assert [t.name for t in again] == ["twice-mountaincar"] and again[0] is first[0]
        task_file.write_text(source.replace("{what}", "second"))
        changed = tasks.load_task_file(task_file)
        assert tasks.get_task("twice-mountaincar") is changed[0] and changed[0].fitness_description == "second"
    finally:
        tasks.unregister("twice-mountaincar")
