"""Prompt files: every built-in task has its own, they render without unknown slots, they state the
facts a reward needs, and a user task without prompt files gets working generic ones."""

from __future__ import annotations

from dataclasses import replace

import pytest

from forge.designers import ParentInfo, load_prompts
from forge.designers import prompts as P
from forge.errors import ForgeError
from forge.tasks import RewardInput, get_task

TASKS = ["cheetah-run", "humanoid-locomotion", "humanoid-standup", "adroit-door"]
OWN_FILES = ("system", "environment", "mutation", "crossover")
FACTS = {
    "cheetah-run": ["observation[8]", "observation[11:17]", "back thigh", "[-1, 1]"],
    "humanoid-locomotion": ["[22:25]", "[275:292]", "1.0-2.0", "(w, x, y, z)", "[-0.4, 0.4]"],
    "humanoid-standup": ["2 (w*y - x*z)", "0.35 m", "0.2 m", "5.0", "[24]"],
    "adroit-door": ["palm_handle_delta", "joint_velocities", "[28] the door hinge", "1.35", "latch"],
}


@pytest.mark.parametrize("name", TASKS)
def test_builtin_tasks_have_their_own_prompts_with_the_facts(name):
    task = get_task(name)
    prompts = load_prompts(task)
    for f in OWN_FILES:
        assert prompts.origins[f].endswith(f"{name}/prompts/{f}.txt"), prompts.origins[f]
    parent = ParentInfo("p", "def compute_reward(observation):\n    return 0.0, {}\n", 1.25, "speed: flat")
    messages = [
        P.initial_messages(task, prompts),
        P.mutation_messages(task, prompts, parent),
        P.crossover_messages(task, prompts, [parent, replace(parent, id="q", fitness=0.5)]),
    ]
    for msgs in messages:
        system = msgs[0]["content"]
        assert "{{" not in system + msgs[1]["content"]
        assert P.signature(task) in system
        assert "temperature" in system and "(reward, components)" in system
        for fact in FACTS[name]:
            assert fact in system, fact
    assert "def compute_reward(observation)" in messages[1][1]["content"]
    assert "1.25" in messages[1][1]["content"] and "speed: flat" in messages[1][1]["content"]
    assert "Reward function B" in messages[2][1]["content"] and "0.5" in messages[2][1]["content"]
    assert P.repair_message(task, prompts, "line 3: bad")["content"].count("line 3: bad") == 1


def test_generic_prompts_for_a_user_task_list_its_inputs(tmp_path):
    task = replace(
        get_task("cheetah-run"), name="my-task", data_dir=tmp_path, description="Balance the pole.",
        reward_inputs=(RewardInput("angle", (), "pole angle (rad)"), RewardInput("cart", (2,), "cart x and velocity")),
    )
    prompts = load_prompts(task)
    assert set(prompts.origins.values()) == {"generic"}
    [system, user] = P.initial_messages(task, prompts)
    assert "def compute_reward(angle: float, cart: np.ndarray)" in system["content"]
    assert "- cart (np.ndarray of shape (2,)): cart x and velocity" in system["content"]
    assert "Balance the pole." in system["content"] and "Write a first reward function" in user["content"]


def test_a_user_prompt_folder_overrides_single_files_and_bad_slots_fail(tmp_path):
    task = get_task("cheetah-run")
    (tmp_path / "mutation.txt").write_text("Change this one: {{parent}} {{fitness_note}}")
    prompts = load_prompts(task, tmp_path)
    assert prompts.origins["mutation"] == str(tmp_path / "mutation.txt")
    assert prompts.origins["system"] == "generic"
    msgs = P.mutation_messages(task, prompts, ParentInfo("p", "code", None))
    assert msgs[1]["content"].startswith("Change this one: ### Reward function A")
    (tmp_path / "mutation.txt").write_text("Score {{parent_fitness}}:\n{{parent_code}}\n{{parent_stats}}")
    blind = P.mutation_messages(task, load_prompts(task, tmp_path), ParentInfo("p", "code", 2.5, "s: 1"), no_fitness=True)
    seen = P.mutation_messages(task, load_prompts(task, tmp_path), ParentInfo("p", "code", 2.5, "s: 1"))
    assert blind[1]["content"] == "Score withheld:\ncode\ns: 1" and seen[1]["content"].startswith("Score 2.5:")
    (tmp_path / "crossover.txt").write_text("Merge {{parnets}}")
    with pytest.raises(ForgeError, match=r"\{\{parnets\}\}.*crossover.txt|crossover.txt.*\{\{parnets\}\}"):
        P.crossover_messages(task, load_prompts(task, tmp_path), [ParentInfo("a", "x"), ParentInfo("b", "y")])
