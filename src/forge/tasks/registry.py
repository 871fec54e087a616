"""Task and embodiment lookup, including user tasks registered in code or loaded from a file."""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

from forge.errors import ForgeError, UnknownTaskError
from forge.tasks.builtin import BUILTIN_EMBODIMENTS, BUILTIN_TASKS
from forge.tasks.spec import Embodiment, RewardInput, TaskSpec

log = logging.getLogger(__name__)

_USER_TASKS: dict[str, TaskSpec] = {}
_FILE_TASKS: dict[str, tuple[str, tuple[str, ...]]] = {}  # resolved path -> (text digest, its task names)
_USER_EMBODIMENTS: dict[str, Embodiment] = {}


_VERSION = 0  # bumped by every register / unregister, so caches keyed by task name can tell


def registry_version() -> int:
    """A counter that changes whenever a task is registered or removed (caches keyed by name use it)."""
    return _VERSION


def register(spec: TaskSpec, embodiment: Embodiment | None = None, overwrite: bool = False) -> TaskSpec:
    """Make a user task available by name to every command and library call in this process.

    If the task's embodiment is unknown, pass ``embodiment`` (or build the spec with
    :func:`gym_task`, which registers one for you).
    """
    if spec.name in BUILTIN_TASKS:
        raise ForgeError(f"{spec.name!r} is a built-in task and cannot be replaced; give your task another name")
    if spec.name in _USER_TASKS:
        if not overwrite:
            raise ForgeError(f"a task named {spec.name!r} exists already; pick another name or pass overwrite=True")
        log.warning("task %r is registered again; the new definition replaces the earlier one", spec.name)
    if embodiment is not None:
        if embodiment.name != spec.embodiment:
            raise ForgeError(f"task {spec.name!r} names embodiment {spec.embodiment!r} but {embodiment.name!r} was given")
        _USER_EMBODIMENTS[embodiment.name] = embodiment
    elif spec.embodiment not in BUILTIN_EMBODIMENTS and spec.embodiment not in _USER_EMBODIMENTS:
        raise ForgeError(f"task {spec.name!r} needs embodiment {spec.embodiment!r}; register it with register(spec, embodiment=...)")
    global _VERSION
    _USER_TASKS[spec.name] = spec
    _VERSION += 1
    return spec


def unregister(name: str) -> None:
    """Remove a user task (built-in tasks cannot be removed)."""
    global _VERSION
    _USER_TASKS.pop(name, None)
    _VERSION += 1


def task_names() -> list[str]:
    return sorted(set(BUILTIN_TASKS) | set(_USER_TASKS))


def get_task(name: str, **options: Any) -> TaskSpec:
    """The task called ``name``; built-in tasks accept their options (e.g. ``fitness_horizon="full"``)."""
    if name in _USER_TASKS:
        if options:
            raise ForgeError(f"user task {name!r} takes no options; got {sorted(options)}")
        return _USER_TASKS[name]
    if name not in BUILTIN_TASKS:
        raise UnknownTaskError(f"unknown task {name!r}; choose one of {', '.join(task_names())} or load yours with --task-file")
    try:
        return BUILTIN_TASKS[name](**options)
    except TypeError as exc:
        raise ForgeError(f"task {name!r} does not take options {sorted(options)}: {exc}") from None


def list_tasks() -> list[TaskSpec]:
    return [get_task(n) for n in task_names()]


def get_embodiment(name: str) -> Embodiment:
    if name in _USER_EMBODIMENTS:
        return _USER_EMBODIMENTS[name]
    if name not in BUILTIN_EMBODIMENTS:
        known = sorted(set(BUILTIN_EMBODIMENTS) | set(_USER_EMBODIMENTS))
        raise ForgeError(f"unknown embodiment {name!r}; choose one of {', '.join(known)}")
    return BUILTIN_EMBODIMENTS[name]


def embodiment_tasks(embodiment: str) -> list[TaskSpec]:
    """Every known task of one embodiment: a prior's buffer stores the reward inputs of all of them."""
    return [t for t in list_tasks() if t.embodiment == embodiment]


def _read_obs_and_action(env, obs, action, info) -> dict[str, np.ndarray]:
    return {"observation": np.asarray(obs, dtype=np.float32), "action": np.asarray(action, dtype=np.float32)}


def gym_task(
    name: str,
    env_id: str,
    fitness: Callable[[Mapping[str, np.ndarray]], float],
    *,
    signals: Mapping[str, Callable[[gym.Env, np.ndarray, np.ndarray, Mapping[str, Any]], float]] | None = None,
    fitness_description: str = "user-defined fitness",
    description: str = "",
    embodiment: str | None = None,
    eval_episodes: int = 5,
    data_dir: str | Path | None = None,
    make_kwargs: Mapping[str, Any] | None = None,
    register_now: bool = True,
    ends_on_fall: bool | None = None,
    task_states: Callable[[np.ndarray], np.ndarray] | None = None,
) -> TaskSpec:
    """A task for any Gymnasium env id with a flat Box observation and action.

    Reward programs read ``observation`` (after the step) and ``action``. ``signals`` maps signal
    names to ``(env, obs, action, info) -> float`` readers; ``fitness`` gets those stacked per episode.
    With no signals given, the one signal ``env_reward`` (the env's own reward) is recorded.
    ``ends_on_fall`` says whether the body's own state can end an episode early (``TaskSpec.ends_on_fall``);
    None reads it from the env: Gymnasium's MuJoCo bodies that can fall (Walker2d, Ant, Hopper,
    Humanoid) keep their ``terminate_when_unhealthy`` choice, and any other env counts as one that
    does not end early. Pass it for an env that ends episodes some other way. ``task_states`` (see
    ``TaskSpec.task_states``) is for an embodiment whose prior explores states this task never visits.
    """
    kwargs = dict(make_kwargs or {})

    def make_env(render_mode: str | None = None, **extra: Any) -> gym.Env:
        return gym.make(env_id, render_mode=render_mode, **{**kwargs, **extra})

    probe = make_env()
    try:
        obs_space, act_space = probe.observation_space, probe.action_space
        if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
            raise ForgeError(f"{env_id} must have Box observation and action spaces to be a FORGE task")
        obs_dim, act_dim = int(np.prod(obs_space.shape)), int(np.prod(act_space.shape))
        max_steps = int(probe.spec.max_episode_steps or 1000) if probe.spec else 1000
        if ends_on_fall is None:
            ends_on_fall = bool(getattr(probe.unwrapped, "_terminate_when_unhealthy", False))
    finally:
        probe.close()

    readers = dict(signals or {})
    names = tuple(readers) or ("env_reward",)

    def read_signals(env, obs, action, info) -> dict[str, np.ndarray]:
        if not readers:
            return {"env_reward": np.float64(info.get("env_reward", 0.0))}
        return {k: np.float64(fn(env, obs, action, info)) for k, fn in readers.items()}

    emb_name = embodiment or name
    spec = TaskSpec(
        name=name,
        embodiment=emb_name,
        env_id=env_id,
        obs_dim=obs_dim,
        act_dim=act_dim,
        max_steps=max_steps,
        make_env=make_env,
        reward_inputs=(
            RewardInput("observation", (obs_dim,), f"the {obs_dim}-dim observation after the step"),
            RewardInput("action", (act_dim,), "the action just applied"),
        ),
        read_reward_inputs=_read_obs_and_action,
        signal_names=names,
        read_signals=read_signals,
        episode_fitness=fitness,
        fitness_description=fitness_description,
        description=description,
        eval_episodes=eval_episodes,
        data_dir=Path(data_dir) if data_dir is not None else None,
        ends_on_fall=ends_on_fall,
        task_states=task_states,
    )
    if register_now:
        emb = None
        if emb_name not in BUILTIN_EMBODIMENTS and emb_name not in _USER_EMBODIMENTS:
            emb = Embodiment(emb_name, obs_dim, act_dim, lambda i: make_env(), {"observation": (0, obs_dim)})
        register(spec, embodiment=emb, overwrite=True)
    return spec


def load_task_file(path: str | Path) -> list[TaskSpec]:
    """Import a Python file that registers tasks (or defines ``TASK``/``TASKS``); return its tasks.

    This is what ``--task-file`` does. The file runs as ordinary Python: it is the user's own code.
    Loading the same file again in one process (two runs, an experiment's cells) returns the tasks it
    registered the first time; a file whose text changed since replaces the tasks it registered then.
    """
    path = Path(path)
    if not path.is_file():
        raise ForgeError(f"task file {path} does not exist; pass the path of a .py file that calls forge.tasks.register")
    key = str(path.resolve())
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    known = _FILE_TASKS.get(key)
    if known is not None:
        if known[0] == digest and all(n in _USER_TASKS for n in known[1]):
            return [_USER_TASKS[n] for n in known[1]]
        for name in known[1]:
            unregister(name)
    before = set(_USER_TASKS)
    module_name = f"forge_user_task_{abs(hash(path.resolve()))}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ForgeError(f"cannot import task file {path}; it must be a Python source file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except ForgeError:
        raise
    except Exception as exc:  # the user's file failed: say where, keep the cause
        raise ForgeError(f"task file {path} raised {type(exc).__name__}: {exc}") from exc
    declared = [getattr(module, "TASK", None), *list(getattr(module, "TASKS", []) or [])]
    for task in declared:
        if isinstance(task, TaskSpec) and task.name not in _USER_TASKS:
            register(task)
    new = [_USER_TASKS[n] for n in sorted(set(_USER_TASKS) - before)]
    named = [t for t in declared if isinstance(t, TaskSpec)]
    found = {t.name: t for t in [*new, *named]}
    if not found:
        raise ForgeError(f"task file {path} registered no task; call forge.tasks.register(...) or define TASK = ...")
    _FILE_TASKS[key] = (digest, tuple(found))
    return list(found.values())
