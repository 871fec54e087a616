"""Tasks: environments, the variables rewards may read, fitness, prompts and starter rewards."""

from forge.tasks import fitness
from forge.tasks.registry import (
    embodiment_tasks,
    get_embodiment,
    get_task,
    gym_task,
    list_tasks,
    load_task_file,
    register,
    task_names,
    unregister,
)
from forge.tasks.rollout import Episode, EvalResult, Policy, evaluate, rollout, run_episode
from forge.tasks.spec import Embodiment, RewardInput, TaskSpec

__all__ = [
    "Embodiment",
    "Episode",
    "EvalResult",
    "Policy",
    "RewardInput",
    "TaskSpec",
    "embodiment_tasks",
    "evaluate",
    "fitness",
    "get_embodiment",
    "get_task",
    "gym_task",
    "list_tasks",
    "load_task_file",
    "register",
    "rollout",
    "run_episode",
    "task_names",
    "unregister",
]
