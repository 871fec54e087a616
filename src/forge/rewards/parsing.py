"""The one place that turns source text (or a syntax tree) into AST objects or code.

CPython 3.11 keeps the recursion bookkeeping of its AST conversion (C tree <-> Python ``ast``
objects) in interpreter-wide state. When two threads are inside ``ast.parse`` or
``compile(tree, ...)`` at once (the garbage collector can run a finaliser in the middle of the
conversion, and the interpreter may switch threads there), the counter of one thread is changed by
the other and the call fails with ``SystemError: AST constructor recursion depth mismatch``. The
evolution loop parses proposals in a thread pool, so a valid reward would be rejected at random.

Every parse and compile of the package goes through :func:`parse` and :func:`compile_tree`, which
hold one process-wide lock. Parsing a reward takes well under a millisecond, so the lock costs
nothing measurable. ``tests/test_rewards_parse_threads.py`` checks both the race and that no other
module parses source on its own.
"""

from __future__ import annotations

import ast
import threading
from types import CodeType

_AST_LOCK = threading.RLock()


def parse(source: str, filename: str = "<unknown>") -> ast.Module:
    """``ast.parse`` under the process-wide AST lock; raises exactly what ``ast.parse`` raises."""
    with _AST_LOCK:
        return ast.parse(source, filename=filename)


def compile_tree(tree: ast.Module, filename: str) -> CodeType:
    """``compile(tree, filename, "exec")`` under the same lock (it converts the tree back to C)."""
    with _AST_LOCK:
        return compile(tree, filename, "exec")
