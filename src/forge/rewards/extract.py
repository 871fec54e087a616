"""Find the ``compute_reward`` source in whatever a language model (or a user) handed us.

LLM replies wrap code in Markdown fences of every flavour, add prose before and after, sometimes
give several blocks (a draft, then a fix), fence with triple quotes instead of backticks, arrive
with Windows line endings or tab indentation, or come indented as a whole because the block sat
inside a list item. Rejecting those replies would waste an LLM call on formatting, so extraction
tries hard, and only gives up, with a sentence that says what to send instead, when no
``def compute_reward`` exists at all.

Extraction never judges the code: a candidate that defines ``compute_reward`` but does not parse is
still returned, so the parse stage can report the syntax error with its line number.
"""

from __future__ import annotations

import ast
import re

from forge.rewards.errors import RewardError
from forge.rewards.parsing import parse

FUNCTION_NAME = "compute_reward"
MAX_TEXT_CHARS = 200_000
"""Longer input is refused outright: no reward needs it and parsing it repeatedly would be slow."""

_DEF_RE = re.compile(rf"^[ \t]*def[ \t]+{FUNCTION_NAME}[ \t]*\(", re.MULTILINE)
_FENCE_RE = re.compile(r"^[ \t]*(```+|~~~+)[ \t]*([A-Za-z0-9_+.-]*)[^\n`]*$")
_QUOTE_FENCE_RE = re.compile(r'^[ \t]*("""|\'\'\')[ \t]*([A-Za-z0-9_+.-]*)[ \t]*$')
_CODE_START_RE = re.compile(r"^[ \t]*(import[ \t]|from[ \t]|def[ \t]|@|#|[A-Za-z_][A-Za-z0-9_]*[ \t]*(:[^=]*)?=[^=])")


def extract_source(text: str) -> str:
    """The source that defines ``compute_reward``, normalised (LF line ends, no common indent).

    ``text`` may be a ``.py`` file or a raw LLM reply. Among several candidate blocks the last one
    that defines ``compute_reward`` wins, because replies that revise their code put the final
    version last. Raises :class:`RewardError` (stage ``extract``) when no definition is found.
    """
    if len(text) > MAX_TEXT_CHARS:
        raise RewardError(
            f"the reward text is {len(text):,} characters long; send at most {MAX_TEXT_CHARS:,} "
            "characters with one compute_reward function",
            stage="extract",
        )
    text = text.replace("\r\n", "\n").replace("\r", "\n").lstrip("\ufeff")
    if not _DEF_RE.search(text):
        raise RewardError(
            f"no `def {FUNCTION_NAME}(...)` was found in the text; reply with one Python code block "
            f"that defines {FUNCTION_NAME}",
            stage="extract",
        )

    # A plain .py file (or a reply that is nothing but code) parses as it is.
    whole = _repair(text)
    if whole is not None and _defines(whole) and _only_code(whole):
        return _finish(whole)

    blocks = _fenced_blocks(text, _FENCE_RE) or []
    candidates = [b for b in blocks if _DEF_RE.search(b)]
    if not candidates:
        candidates = [b for b in _quote_blocks(text) if _DEF_RE.search(b)]
    parsed = [(_repair(b), b) for b in candidates]
    good = [src for src, _ in parsed if src is not None and _defines(src)]
    if good:
        return _finish(good[-1])

    window = _code_window(text)
    if window is not None:
        return _finish(window)
    if whole is not None and _defines(whole):  # parses, but holds more than a module should
        return _finish(whole)
    # Something defines compute_reward but nothing parses: hand back the most likely block so the
    # parse stage can point at the syntax error.
    raw = candidates[-1] if candidates else _from_last_def(text)
    return _finish(_dedent(raw))


# ------------------------------------------------------------------------------------- candidates


def _fenced_blocks(text: str, fence_re: re.Pattern[str]) -> list[str]:
    """Contents of ``` / ~~~ fenced blocks; an unclosed final fence runs to the end of the text."""
    lines = text.split("\n")
    blocks: list[str] = []
    i = 0
    while i < len(lines):
        m = fence_re.match(lines[i])
        if not m:
            i += 1
            continue
        marker = m.group(1)
        j = i + 1
        while j < len(lines):
            close = fence_re.match(lines[j])
            if close and close.group(1)[0] == marker[0] and len(close.group(1)) >= len(marker) and not close.group(2):
                break
            j += 1
        blocks.append("\n".join(lines[i + 1 : j]))
        i = j + 1
    return blocks


def _quote_blocks(text: str) -> list[str]:
    """Blocks fenced by lines that hold only triple quotes.

    Triple-quote lines also open and close docstrings, so pairing them is ambiguous. We offer both
    readings: consecutive pairs, and the outermost pair; the caller keeps whichever parses.
    """
    lines = text.split("\n")
    marks = [i for i, line in enumerate(lines) if _QUOTE_FENCE_RE.match(line)]
    blocks = []
    if len(marks) >= 2:
        blocks.append("\n".join(lines[marks[0] + 1 : marks[-1]]))
        for a, b in zip(marks[0::2], marks[1::2]):
            blocks.append("\n".join(lines[a + 1 : b]))
    elif len(marks) == 1:  # opened, never closed
        blocks.append("\n".join(lines[marks[0] + 1 :]))
    return blocks


def _code_window(text: str) -> str | None:
    """Bare code with prose around it: the widest run of lines around the last ``def
    compute_reward`` that parses and holds only imports, assignments and functions."""
    lines = text.split("\n")
    starts = [m.start() for m in _DEF_RE.finditer(text)]
    def_line = text.count("\n", 0, starts[-1])
    end = _function_end(lines, def_line)
    best_start = None
    for start in [k for k in range(def_line) if _CODE_START_RE.match(lines[k])] + [def_line]:
        src = _repair("\n".join(lines[start:end]))
        if src is not None and _only_code(src) and _defines(src):
            best_start = start
            break
    if best_start is None:
        return None
    best = _repair("\n".join(lines[best_start:end]))
    for stop in range(len(lines), end, -1):  # helpers defined after compute_reward
        if not lines[stop - 1].strip():
            continue
        src = _repair("\n".join(lines[best_start:stop]))
        if src is not None and _only_code(src) and _defines(src):
            return src
    return best


def _function_end(lines: list[str], def_line: int) -> int:
    """Index one past the last line of the function that starts at ``def_line`` (by indentation)."""
    indent = _indent(lines[def_line])
    end = def_line + 1
    header_open = lines[def_line].rstrip().endswith(":") is False
    for k in range(def_line + 1, len(lines)):
        line = lines[k]
        if not line.strip():
            continue
        if header_open:  # a signature spread over several lines
            end = k + 1
            if line.rstrip().endswith(":"):
                header_open = False
            continue
        if _indent(line) <= indent:
            break
        end = k + 1
    return end


def _from_last_def(text: str) -> str:
    lines = text.split("\n")
    def_line = text.count("\n", 0, [m.start() for m in _DEF_RE.finditer(text)][-1])
    return "\n".join(lines[def_line : _function_end(lines, def_line)])


# ---------------------------------------------------------------------------------------- repairs


def _repair(block: str) -> str | None:
    """The block made parseable by the cheap fixes (dedent, tab width), or None."""
    seen = set()
    for variant in (block, block.expandtabs(8), block.expandtabs(4)):
        for candidate in (variant, _dedent(variant)):
            if candidate in seen:
                continue
            seen.add(candidate)
            if _parses(candidate):
                return candidate
    return None


def _dedent(block: str) -> str:
    """Remove the indentation common to all code lines; comment and blank lines do not count,
    because a flush-left comment in an indented block would otherwise stop the dedent."""
    lines = block.split("\n")
    code = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not code:
        return block
    cut = min(_indent_chars(ln) for ln in code)
    if cut == 0:
        return block
    out = []
    for ln in lines:
        lead = _indent_chars(ln)
        out.append(ln[min(cut, lead) :] if ln.strip() else "")
    return "\n".join(out)


def _indent_chars(line: str) -> int:
    return len(line) - len(line.lstrip(" \t"))


def _indent(line: str) -> int:
    return len(line.expandtabs(8)) - len(line.expandtabs(8).lstrip(" "))


def _parses(src: str) -> bool:
    try:
        parse(src)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return False
    return True


def _tree(src: str) -> ast.Module | None:
    try:
        return parse(src)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None


def _defines(src: str) -> bool:
    tree = _tree(src)
    return tree is not None and any(
        isinstance(node, ast.FunctionDef) and node.name == FUNCTION_NAME for node in tree.body
    )


def _only_code(src: str) -> bool:
    """True unless a top-level statement looks like prose that happens to parse (a lone word is a
    valid expression). Statements a reward may not hold (classes, loops) still count as code:
    the validator rejects them with a reason, which beats silently cutting them away."""
    tree = _tree(src)
    if tree is None:
        return False
    for node in tree.body:
        if isinstance(node, ast.Expr) and not isinstance(node.value, (ast.Constant, ast.Call)):
            return False  # a lone word or phrase that happens to be an expression
    return True


def _strip_main_guard(src: str) -> str:
    """Drop top-level ``if __name__ == "__main__":`` blocks: LLMs append them to demo the function,
    and they are test scaffolding, not part of the reward."""
    tree = _tree(src)
    if tree is None:
        return src
    lines = src.split("\n")
    drop: set[int] = set()
    for node in tree.body:
        test = node.test if isinstance(node, ast.If) else None
        if (
            isinstance(test, ast.Compare)
            and isinstance(test.left, ast.Name)
            and test.left.id == "__name__"
            and node.end_lineno is not None
        ):
            drop.update(range(node.lineno - 1, node.end_lineno))
    if not drop:
        return src
    return "\n".join(line for i, line in enumerate(lines) if i not in drop)


def _finish(src: str) -> str:
    src = _strip_main_guard(src)
    lines = [ln.rstrip() for ln in src.split("\n")]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    return "\n".join(lines) + "\n"
