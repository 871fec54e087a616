"""Extraction of compute_reward from raw LLM replies and files."""

from __future__ import annotations

import ast

import pytest

from forge.rewards import RewardError, extract_source

FN = "def compute_reward(obs):\n    v = obs[8]\n    return v, {'v': v}\n"


def _defines(src: str, marker: str | None = None) -> None:
    tree = ast.parse(src)
    names = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert "compute_reward" in names
    if marker is not None:
        assert marker in src


def test_plain_file_is_returned_whole():
    text = "import numpy as np\n\nSCALE = 2.0\n\n" + FN + "\ndef helper(x):\n    return x\n"
    src = extract_source(text)
    assert src == text.rstrip() + "\n"


@pytest.mark.parametrize("fence", ["```python", "```py", "```", "```Python", "~~~python", "```python3"])
def test_fenced_block_with_prose(fence):
    close = "~~~" if fence.startswith("~") else "```"
    text = f"Here is a reward that runs fast.\n\n{fence}\n{FN}{close}\n\nIt rewards forward velocity."
    src = extract_source(text)
    _defines(src)
    assert "Here is" not in src and "It rewards" not in src


def test_several_blocks_take_the_last_defining_compute_reward():
    text = (
        "First a helper:\n```python\ndef helper(x):\n    return x\n```\n"
        "Draft:\n```python\ndef compute_reward(obs):\n    return 1.0, {'draft': 1.0}\n```\n"
        "Improved:\n```python\ndef compute_reward(obs):\n    return 2.0, {'final': 2.0}\n```\n"
        "Example output:\n```\nreward = 2.0\n```\n"
    )
    src = extract_source(text)
    assert "final" in src and "draft" not in src and "helper" not in src


def test_triple_quote_fence():
    text = 'Reward:\n"""\n' + FN + '"""\nDone.'
    _defines(extract_source(text))


def test_triple_quote_fence_with_docstring_inside():
    body = 'def compute_reward(obs):\n    """\n    Reward forward speed.\n    """\n    return obs[8], {}\n'
    text = 'Here:\n"""python\n' + body + '"""\nThat is all.'
    src = extract_source(text)
    _defines(src, "Reward forward speed")


def test_crlf_and_tabs():
    text = "```python\r\ndef compute_reward(obs):\r\n\tv = obs[8]\r\n\tif v > 0:\r\n\t\tv = v * 2\r\n\treturn v, {}\r\n```\r\n"
    src = extract_source(text)
    assert "\r" not in src
    _defines(src)


def test_mixed_tabs_and_spaces_recovered():
    text = "def compute_reward(obs):\n    v = obs[8]\n\treturn v, {}\n"  # tab = one level at width 4
    src = extract_source(text)
    _defines(src)


def test_indented_block_is_dedented():
    text = "1. The reward:\n\n    ```python\n    import math\n    def compute_reward(obs):\n        return math.tanh(obs[8]), {}\n    ```\n"
    src = extract_source(text)
    assert src.startswith("import math\ndef compute_reward")


def test_flush_comment_in_indented_block():
    text = "    def compute_reward(obs):\n# speed term\n        return obs[8], {}\n"
    _defines(extract_source(text))


def test_bare_code_between_prose():
    text = (
        "Sure! I will reward speed.\n\nimport numpy as np\n\ndef compute_reward(obs, action):\n"
        "    return obs[8] - 0.1 * np.sum(action ** 2), {}\n\nThis reward balances speed and effort.\n"
    )
    src = extract_source(text)
    assert src.startswith("import numpy as np")
    assert "balances" not in src and "Sure" not in src


def test_bare_code_keeps_helper_defined_after():
    text = "Reward below.\ndef compute_reward(obs):\n    return speed(obs), {}\n\ndef speed(obs):\n    return obs[8]\nThanks."
    src = extract_source(text)
    assert "def speed" in src and "Thanks" not in src


def test_unclosed_fence_runs_to_end():
    text = "```python\n" + FN
    _defines(extract_source(text))


def test_think_section_and_final_answer():
    text = (
        "<think>maybe\n```python\ndef compute_reward(obs):\n    return 0.0, {'old': 0.0}\n```\n</think>\n"
        "Final:\n```python\ndef compute_reward(obs):\n    return obs[8], {'new': obs[8]}\n```"
    )
    assert "new" in extract_source(text)


def test_broken_code_still_returned_for_the_parser():
    text = "```python\ndef compute_reward(obs)\n    return obs[8], {}\n```"
    src = extract_source(text)
    assert src.startswith("def compute_reward(obs)")


@pytest.mark.parametrize(
    "text",
    ["", "I cannot help with that.", "```python\ndef reward(obs):\n    return 1.0, {}\n```", "compute_reward = 3"],
)
def test_no_function_is_a_clear_error(text):
    with pytest.raises(RewardError) as info:
        extract_source(text)
    assert info.value.stage == "extract"
    assert "compute_reward" in str(info.value)
    assert "\n" not in str(info.value)


def test_oversized_text_is_refused():
    with pytest.raises(RewardError) as info:
        extract_source("x" * 300_000 + "\ndef compute_reward(obs):\n    return 0, {}\n")
    assert info.value.stage == "extract"


def test_main_guard_demo_is_dropped():
    text = (
        "```python\nimport numpy as np\n\ndef compute_reward(obs):\n    return obs[8], {}\n\n"
        "if __name__ == '__main__':\n    print(compute_reward(np.zeros(17)))\n```"
    )
    src = extract_source(text)
    assert "__main__" not in src and "print" not in src
    assert src.startswith("import numpy as np")
