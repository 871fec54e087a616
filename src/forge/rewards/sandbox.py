"""Turn validated source into a callable with a restricted namespace.

The program's globals hold NumPy (as ``np`` and ``numpy``), ``math`` and a small dict of safe
builtins; there is no ``__build_class__``, no ``open`` and an ``__import__`` that hands out only
the three allowed modules. This is defence in depth behind the validator, not a security boundary
on its own: the boundary is validator + namespace + the trial process with its limits.

Annotations are removed from the tree before compiling. LLMs annotate with ``Tuple[...]`` or
``np.ndarray`` and forget the import; since annotations would be evaluated when the function is
defined, keeping them would reject good rewards for a cosmetic reason.
"""

from __future__ import annotations

import ast
import builtins
import hashlib
import linecache
import math
import traceback
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Callable

import numpy as np

from forge.rewards.allowlist import ALLOWED_MODULES, SAFE_BUILTIN_NAMES
from forge.rewards.errors import RewardError, shorten, where
from forge.rewards.extract import FUNCTION_NAME
from forge.rewards.parsing import compile_tree
from forge.rewards.validate import parse_source


def _no_print(*args: Any, **kwargs: Any) -> None:
    """``print`` for reward programs: accepted and ignored."""


def _guarded_import(name: str, globals: Any = None, locals: Any = None, fromlist: Any = (), level: int = 0) -> Any:
    if level != 0 or name.partition(".")[0] not in ALLOWED_MODULES:
        raise ImportError(f"reward programs may import only numpy, math and typing, not {name!r}")
    return builtins.__import__(name, globals, locals, fromlist, level)


def safe_builtins() -> dict[str, Any]:
    """A fresh builtins dict per program, so one program cannot alter another's."""
    table = {name: getattr(builtins, name) for name in SAFE_BUILTIN_NAMES if name not in ("True", "False", "None")}
    table["print"] = _no_print
    table["__import__"] = _guarded_import
    return table


class _StripAnnotations(ast.NodeTransformer):
    def visit_arg(self, node: ast.arg) -> ast.arg:
        node.annotation = None
        return node

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.FunctionDef:
        node.returns = None
        self.generic_visit(node)
        return node

    def visit_AnnAssign(self, node: ast.AnnAssign) -> ast.AST:
        if node.value is None:
            return ast.copy_location(ast.Pass(), node)
        return ast.copy_location(ast.Assign(targets=[node.target], value=node.value), node)


@dataclass(frozen=True)
class CompiledProgram:
    """The program's ``compute_reward`` and the file name its tracebacks carry."""

    fn: Callable[..., Any]
    filename: str


def program_filename(source: str) -> str:
    return f"<reward-{hashlib.sha1(source.encode()).hexdigest()[:10]}>"


def compile_program(source: str) -> CompiledProgram:
    """Compile and execute the module; return its ``compute_reward``.

    Module-level code runs here, so callers run it in the trial process first (it may only hold
    imports, constants and functions, but a constant can still be an expensive expression).
    """
    tree = _StripAnnotations().visit(parse_source(source))
    ast.fix_missing_locations(tree)
    filename = program_filename(source)
    try:
        code = compile_tree(tree, filename)
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise RewardError(f"the program cannot be compiled: {exc}", stage="parse") from None
    lines = source.splitlines(keepends=True)
    linecache.cache[filename] = (len(source), None, lines, filename)
    namespace: dict[str, Any] = {
        "__builtins__": safe_builtins(),
        "__name__": "reward_program",
        "np": np,
        "numpy": np,
        "math": math,
    }
    try:
        exec(code, namespace)
    except Exception as exc:
        raise user_error(exc, filename, "the program failed while loading", stage="trial") from None
    fn = namespace.get(FUNCTION_NAME)
    if not callable(fn):
        raise RewardError(f"the program does not define a function {FUNCTION_NAME}", stage="validate")
    return CompiledProgram(fn, filename)


def user_frames(tb: TracebackType | None, filename: str) -> list[traceback.FrameSummary]:
    """The traceback frames that belong to the reward program (not to FORGE or NumPy)."""
    return [f for f in traceback.extract_tb(tb) if f.filename == filename]


def user_error(exc: BaseException, filename: str, what: str, *, stage: str, row: int | None = None) -> RewardError:
    """A :class:`RewardError` for an exception raised inside the program, traceback in ``details``.

    The sentence names the exception and the program line it came from; the details hold only the
    program's own frames, which is what an LLM can act on.
    """
    frames = user_frames(exc.__traceback__, filename)
    lineno = frames[-1].lineno if frames else None
    snippet = shorten(frames[-1].line) if frames and frames[-1].line else None
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, RecursionError):
        text = "recursion too deep"
    elif isinstance(exc, MemoryError):
        text = "out of memory"
    elif isinstance(exc, ValueError) and "read-only" in text:
        text += " (inputs are read-only; work on a copy such as obs.copy())"
    message = f"{what}{where(stage, row)} with {type(exc).__name__}" + (f": {text}" if text else "")
    listing = "".join(traceback.format_list(frames[-20:]))
    details = "Traceback (most recent call last):\n" + listing + "".join(
        traceback.format_exception_only(type(exc), exc)
    )
    return RewardError(message, stage=stage, lineno=lineno, snippet=snippet, details=details)
