"""Prompt files: where they live, how their slots are filled, how chat messages are assembled.

Each task keeps its prompts as plain text in ``<task data dir>/prompts/``:

``system.txt``
    the designer's role, the task, the output contract and the rules a reward must follow;
``environment.txt``
    the facts an LLM cannot guess: observation layout and indices, action space, termination and
    the exact variables ``compute_reward`` may take;
``initial.txt``, ``mutation.txt``, ``crossover.txt``
    the request for each evolutionary operation, with slots for the parents;
``repair.txt``
    the follow-up sent when a reply was rejected, with a slot for the error.

Any file a task lacks falls back to a generic template built from ``task.reward_inputs``, so a user
task registered without prompts still works, and a user can override just one file. Slots are
written ``{{name}}``; braces in code and JSON inside the files are left alone. A slot name the
renderer does not know is an error naming the file, because a typo would otherwise silently reach
the LLM.

Messages are ``[system: system + environment, user: operation]``. Keeping the long, fixed text in
the first message makes every request of a run share one prefix, which servers such as vLLM and
SGLang cache.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

from forge.designers.base import ParentInfo
from forge.errors import ForgeError
from forge.tasks.spec import TaskSpec

PROMPT_FILES = ("system", "environment", "initial", "mutation", "crossover", "repair")
SLOT = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")
_LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"

GENERIC: dict[str, str] = {
    "system": """\
You design reward functions for reinforcement learning. A policy will be trained to maximise the
reward you write, and it is judged afterwards by a separate task score that you cannot change.

Task ({{task_name}}): {{task_description}}
How the trained policy is scored: {{fitness_description}}.
Episodes last at most {{max_steps}} steps.

Write one Python function with this signature (you may drop arguments you do not need, but you may
not add any):

    {{signature}}

It is called once per environment step, after the step, and must return a pair
(reward, components): the total reward as a float, and a dict that maps a short name for every
term you added up to that term's float value. The components are logged during training and shown
back to you later, so name them clearly.

Rules:
1. Read only the arguments listed above: {{input_names}}. There is no other state, no previous
   step, no episode counter and no simulator handle.
2. You may import numpy (as np) and math, nothing else. No files, printing, randomness or globals.
3. Whenever you squash a term through a transformation such as np.exp(-d / t) or np.tanh(x / t),
   give that transformation its own temperature: a named local variable assigned a number inside
   the function (for example `height_temperature = 0.3`), never an argument. Set each temperature
   for the scale of the quantity it divides.
4. Give every weighted term a named weight variable too (for example `speed_weight = 1.0`), so the
   balance between terms is easy to read and to tune.
5. Terms must not fight each other, and the total should stay in a moderate range (roughly -10 to
   10 per step); a few terms that each mean something beat many small ones.

Answer with a short explanation of your design followed by exactly one ```python code block that
holds the complete function and its imports.""",
    "environment": """\
Environment: {{env_id}} ({{obs_dim}}-dim observation, {{act_dim}}-dim action).

Variables compute_reward may take:
{{inputs}}""",
    "initial": """\
Write a first reward function for this task. Think about which behaviour the task score rewards and
which intermediate behaviours lead there, then write the function. Start with a brief explanation
of each component, then give the code.""",
    "mutation": """\
Below is a reward function that was used to train a policy for this task, together with the
statistics of its components recorded during training. {{fitness_note}}

{{parent}}

Improve it by changing one component only. Reading the statistics helps: a component that barely
moves over training is not being optimised as written, so rescale it (its weight or its
temperature), rewrite it, or remove it; a component that dwarfs all others probably drowns them.

First say which component you change and why you expect it to help, then give the complete
modified function in one ```python code block. Keep the (reward, components) return format, the
named temperature for every transformed term, and only the allowed arguments.""",
    "crossover": """\
Below are {{n_parents}} reward functions that were used to train policies for this task, each with
the statistics of its components recorded during training. {{fitness_note}}

{{parents}}

Combine them into one better reward function: keep the components that seem to work (those that
grew during training, and those of the stronger programs), drop the ones that stayed flat or
conflict, and rebalance the weights so no single term dominates.

First explain which components you take from which program and why, then give the complete
combined function in one ```python code block. Keep the (reward, components) return format, the
named temperature for every transformed term, and only the allowed arguments.""",
    "repair": """\
Your reward function could not be used:

{{error}}

Fix this problem and reply with the complete corrected function in one ```python code block. Keep
the signature limited to the allowed arguments ({{input_names}}) and return (reward, components).""",
}


@dataclass(frozen=True)
class PromptSet:
    """The six templates of one task, with where each came from (a file path or ``"generic"``)."""

    templates: Mapping[str, str]
    origins: Mapping[str, str] = field(default_factory=dict)

    def template(self, name: str) -> str:
        return self.templates[name]

    def render(self, name: str, values: Mapping[str, str]) -> str:
        return render_template(self.templates[name], values, where=self.origins.get(name, name))


def load_prompts(task: TaskSpec, prompt_dir: str | Path | None = None) -> PromptSet:
    """The task's prompt templates: files from ``prompt_dir`` (default ``task.prompt_dir``), generic
    templates for any file missing."""
    folder = Path(prompt_dir) if prompt_dir is not None else task.prompt_dir
    templates: dict[str, str] = {}
    origins: dict[str, str] = {}
    for name in PROMPT_FILES:
        path = folder / f"{name}.txt" if folder is not None else None
        if path is not None and path.is_file():
            templates[name] = path.read_text(encoding="utf-8").strip("\n")
            origins[name] = str(path)
        else:
            templates[name] = GENERIC[name]
            origins[name] = "generic"
    return PromptSet(templates, origins)


def render_template(template: str, values: Mapping[str, str], where: str = "template") -> str:
    """Fill every ``{{slot}}``; an unknown slot is a :class:`ForgeError` naming the template."""
    missing = sorted({m.group(1) for m in SLOT.finditer(template)} - set(values))
    if missing:
        raise ForgeError(
            f"prompt template {where} uses unknown slot(s) {', '.join('{{' + m + '}}' for m in missing)}; "
            f"the slots available are {', '.join(sorted(values))}"
        )
    return SLOT.sub(lambda m: str(values[m.group(1)]), template)


# ------------------------------------------------------------------ task facts


def _type_of(shape: tuple[int, ...]) -> str:
    return "float" if not shape else "np.ndarray"


def signature(task: TaskSpec) -> str:
    """The full ``compute_reward`` signature with every variable the task offers."""
    args = ", ".join(f"{spec.name}: {_type_of(spec.shape)}" for spec in task.reward_inputs)
    return f"def compute_reward({args}) -> tuple[float, dict[str, float]]:"


def describe_inputs(task: TaskSpec) -> str:
    lines = []
    for spec in task.reward_inputs:
        kind = "float" if not spec.shape else f"np.ndarray of shape {tuple(spec.shape)}"
        lines.append(f"- {spec.name} ({kind}): {spec.description}")
    names = task.reward_input_names
    if "observation" in names and "obs" not in names:
        lines.append("- (`obs` is accepted as another name for `observation`.)")
    return "\n".join(lines)


def task_values(task: TaskSpec) -> dict[str, str]:
    """The slots every template may use."""
    return {
        "task_name": task.name,
        "task_description": task.description or f"the task {task.name}",
        "fitness_description": task.fitness_description,
        "signature": signature(task),
        "input_names": ", ".join(task.reward_input_names),
        "inputs": describe_inputs(task),
        "max_steps": str(task.max_steps),
        "obs_dim": str(task.obs_dim),
        "act_dim": str(task.act_dim),
        "env_id": task.env_id,
    }


# ------------------------------------------------------------------ parents


def format_fitness(value: float) -> str:
    return f"{value:.4g}"


def render_parent(parent: ParentInfo, label: str, *, show_fitness: bool) -> str:
    """One parent as the LLM sees it: header, optional fitness, code, component statistics."""
    lines = [f"### Reward function {label}"]
    if show_fitness and parent.fitness is not None:
        lines.append(f"Fitness (task score of the policy it trained): {format_fitness(parent.fitness)}")
    if show_fitness and parent.behaviour:
        lines.append(f"How its policy behaved in evaluation: {parent.behaviour}")
    lines += ["```python", parent.source.strip("\n"), "```"]
    stats = parent.component_stats.strip()
    lines.append("Component statistics recorded during training:")
    lines.append(stats if stats else "(none recorded for this function)")
    return "\n".join(lines)


def fitness_note(task: TaskSpec, parents: Sequence[ParentInfo], show_fitness: bool) -> str:
    if not show_fitness:
        return "Task scores are withheld in this run: judge the functions by their code and statistics alone."
    if all(p.fitness is None for p in parents):
        return "No task score is known for these functions yet: judge them by their code and statistics."
    return f"Each function is listed with the task score its policy reached ({task.fitness_description}); higher is better."


# ------------------------------------------------------------------ messages


def _base_messages(task: TaskSpec, prompts: PromptSet, user: str) -> list[dict]:
    values = task_values(task)
    system = prompts.render("system", values).strip() + "\n\n" + prompts.render("environment", values).strip()
    return [{"role": "system", "content": system}, {"role": "user", "content": user.strip()}]


def initial_messages(task: TaskSpec, prompts: PromptSet) -> list[dict]:
    return _base_messages(task, prompts, prompts.render("initial", task_values(task)))


def mutation_messages(task: TaskSpec, prompts: PromptSet, parent: ParentInfo, *, no_fitness: bool = False) -> list[dict]:
    show = not no_fitness
    values = dict(task_values(task))
    values["parent"] = render_parent(parent, "A", show_fitness=show)
    values["parents"] = values["parent"]
    values["n_parents"] = "1"
    # finer slots for user templates that lay the parent out themselves
    values["parent_code"] = parent.source.strip("\n")
    values["parent_fitness"] = (
        format_fitness(parent.fitness) if show and parent.fitness is not None else ("withheld" if not show else "unknown")
    )
    values["parent_stats"] = parent.component_stats.strip() or "(none recorded)"
    values["fitness_note"] = fitness_note(task, [parent], show)
    return _base_messages(task, prompts, prompts.render("mutation", values))


def crossover_messages(
    task: TaskSpec, prompts: PromptSet, parents: Sequence[ParentInfo], *, no_fitness: bool = False
) -> list[dict]:
    if len(parents) < 2:
        raise ValueError(f"crossover needs at least two parents, got {len(parents)}")
    if len(parents) > len(_LETTERS):
        raise ValueError(f"crossover takes at most {len(_LETTERS)} parents, got {len(parents)}")
    show = not no_fitness
    values = dict(task_values(task))
    values["parents"] = "\n\n".join(render_parent(p, _LETTERS[i], show_fitness=show) for i, p in enumerate(parents))
    values["parent"] = values["parents"]
    values["n_parents"] = str(len(parents))
    values["fitness_note"] = fitness_note(task, parents, show)
    return _base_messages(task, prompts, prompts.render("crossover", values))


def repair_message(task: TaskSpec, prompts: PromptSet, error: str) -> dict:
    values = dict(task_values(task))
    values["error"] = error.strip()
    return {"role": "user", "content": prompts.render("repair", values).strip()}


def prompt_text(messages: Sequence[Mapping[str, str]]) -> str:
    """A readable transcript of messages (what ``forge propose`` writes next to the JSON)."""
    parts = []
    for msg in messages:
        parts.append(f"===== {msg.get('role', '?')} =====\n{msg.get('content', '')}")
    return "\n\n".join(parts) + "\n"
