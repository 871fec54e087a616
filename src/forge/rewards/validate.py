"""Static checks on a reward program's syntax tree, before any of it runs.

The validator is the first wall of the sandbox (restricted builtins and the trial process are the
others). It is an allow-list throughout: of syntax node types, of importable modules, of NumPy and
math attributes, of builtins. Whatever it does not know is refused with the line and a reason, so
the LLM that wrote the program learns what to change.

It also checks the contract: a top-level ``compute_reward`` whose arguments are reward inputs of
the task (any subset, any order; ``obs`` stands for ``observation``) and that returns a pair.
"""

from __future__ import annotations

import ast
import builtins
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Mapping

from forge.rewards.allowlist import (
    ALLOWED_MODULES,
    FORBIDDEN_ATTRIBUTES,
    FORBIDDEN_NAMES,
    INJECTED_MODULES,
    MODULE_ALLOWED,
    NUMPY_SUBMODULES,
    SAFE_BUILTIN_NAMES,
)
from forge.rewards.errors import RewardError, shorten
from forge.rewards.extract import FUNCTION_NAME
from forge.rewards.parsing import parse

if TYPE_CHECKING:
    from forge.tasks.spec import TaskSpec

OBS_ALIAS = "obs"
MAX_SOURCE_CHARS = 100_000
_UFUNC_METHODS = frozenset({"reduce", "accumulate", "outer", "reduceat"})

_ALLOWED_NODES: frozenset[type] = frozenset(
    getattr(ast, name)
    for name in """
    Module FunctionDef Lambda arguments arg keyword Return Delete Assign AugAssign AnnAssign For
    While If With withitem Raise Try TryStar ExceptHandler Assert Import ImportFrom alias Nonlocal
    Expr Pass Break Continue BoolOp NamedExpr BinOp UnaryOp IfExp Dict Set ListComp SetComp
    DictComp GeneratorExp comprehension Compare Call FormattedValue JoinedStr Constant Attribute
    Subscript Starred Name List Tuple Slice Match match_case MatchValue MatchSingleton
    MatchSequence MatchMapping MatchClass MatchStar MatchAs MatchOr
    Load Store Del And Or Add Sub Mult MatMult Div Mod Pow LShift RShift BitOr BitXor BitAnd
    FloorDiv Invert Not UAdd USub Eq NotEq Lt LtE Gt GtE Is IsNot In NotIn
    """.split()
    if hasattr(ast, name)
)
_NODE_REASONS = {
    "ClassDef": "classes are not allowed in reward programs",
    "AsyncFunctionDef": "async code is not allowed in reward programs",
    "AsyncFor": "async code is not allowed in reward programs",
    "AsyncWith": "async code is not allowed in reward programs",
    "Await": "async code is not allowed in reward programs",
    "Global": "`global` is not allowed: a reward must not keep state between calls",
    "Yield": "generators are not allowed: compute_reward must return (reward, components)",
    "YieldFrom": "generators are not allowed: compute_reward must return (reward, components)",
}
_TOP_LEVEL = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.Assign, ast.AnnAssign, ast.Pass)


@dataclass(frozen=True)
class Binding:
    """Which task input each argument of ``compute_reward`` receives, in call order."""

    arg_names: tuple[str, ...]
    input_keys: tuple[str, ...]


def accepted_arg_names(input_names: Iterable[str]) -> dict[str, str]:
    """Argument name -> task input name; ``obs`` is added for tasks with an ``observation`` input."""
    names = {n: n for n in input_names}
    if "observation" in names and OBS_ALIAS not in names:
        names[OBS_ALIAS] = "observation"
    return names


def bind_arguments(arg_names: Iterable[str], input_names: Iterable[str]) -> Binding:
    accepted = accepted_arg_names(input_names)
    args = tuple(arg_names)
    return Binding(args, tuple(accepted[a] for a in args))


def parse_source(source: str) -> ast.Module:
    """``ast.parse`` with every failure turned into a ``parse``-stage :class:`RewardError`."""
    if len(source) > MAX_SOURCE_CHARS:
        raise RewardError(
            f"the program is {len(source):,} characters long; a reward needs far fewer than {MAX_SOURCE_CHARS:,}",
            stage="parse",
        )
    try:
        return parse(source, filename="<reward>")
    except SyntaxError as exc:
        text = exc.text.strip() if exc.text else None
        raise RewardError(
            f"syntax error: {exc.msg}", stage="parse", lineno=exc.lineno, snippet=shorten(text) if text else None
        ) from None
    except (RecursionError, MemoryError, ValueError) as exc:
        reason = "it is nested too deeply" if not isinstance(exc, ValueError) else str(exc)
        raise RewardError(f"the program cannot be parsed: {reason}", stage="parse") from None


def validate_source(source: str, task: "TaskSpec") -> tuple[str, ...]:
    """Check ``source`` statically; return ``compute_reward``'s argument names in order.

    Raises :class:`RewardError` (stage ``parse`` or ``validate``) naming the first offending line.
    """
    return validate_tree(parse_source(source), source, task.reward_input_names, task.name)


def validate_tree(
    tree: ast.Module, source: str, input_names: Iterable[str], task_name: str = "this task"
) -> tuple[str, ...]:
    checker = _Checker(source)
    try:
        checker.check_module(tree)
        return _check_signature(tree, source, accepted_arg_names(input_names), task_name)
    except RecursionError:
        raise RewardError("the program is nested too deeply to check", stage="validate") from None


# ---------------------------------------------------------------------------------------- checker


class _Checker(ast.NodeVisitor):
    def __init__(self, source: str) -> None:
        self.source = source
        self.modules: dict[str, tuple[str, str]] = {k: (v, "") for k, v in INJECTED_MODULES.items()}
        self.bound: set[str] = set()
        self.loaded: dict[str, ast.Name] = {}

    # -- helpers
    def fail(self, node: ast.AST, message: str) -> None:
        lineno = getattr(node, "lineno", None)
        segment = None
        try:
            segment = ast.get_source_segment(self.source, node)
        except Exception:  # positions can be missing on synthetic nodes
            segment = None
        if segment is None and lineno is not None:
            lines = self.source.splitlines()
            segment = lines[lineno - 1] if 0 < lineno <= len(lines) else None
        if segment and "\n" in segment:  # a whole function or block: its first line says enough
            segment = segment.split("\n", 1)[0].rstrip(":") + ":"
        raise RewardError(message, stage="validate", lineno=lineno, snippet=shorten(segment) if segment else None)

    def check_module(self, tree: ast.Module) -> None:
        for node in tree.body:
            if isinstance(node, _TOP_LEVEL):
                continue
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue  # docstring
            if type(node) in _ALLOWED_NODES:
                kind = type(node).__name__.lower()
                self.fail(
                    node,
                    f"only imports, constants and function definitions may appear at the top level (found `{kind}`); "
                    "move this code into compute_reward",
                )
        for node in ast.walk(tree):  # imports first: they decide which names are modules
            if isinstance(node, ast.Import):
                self.check_import(node)
            elif isinstance(node, ast.ImportFrom):
                self.check_import_from(node)
        self.visit(tree)
        self.check_names()

    # -- imports
    def check_import(self, node: ast.Import) -> None:
        for alias in node.names:
            root, _, rest = alias.name.partition(".")
            if root not in ALLOWED_MODULES:
                self.fail(node, "only numpy, math and typing may be imported")
            if rest and not (root == "numpy" and rest in NUMPY_SUBMODULES):
                self.fail(node, f"`{alias.name}` may not be imported; use numpy's array maths, math or typing")
            if alias.asname:
                self.bind_module(node, alias.asname, root, rest)
            else:
                self.bind_module(node, root, root, "")

    def check_import_from(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        root, _, rest = module.partition(".")
        if node.level or root not in ALLOWED_MODULES:
            self.fail(node, "only numpy, math and typing may be imported")
        if rest and not (root == "numpy" and rest in NUMPY_SUBMODULES):
            self.fail(node, f"`{module}` may not be imported; use numpy's array maths, math or typing")
        for alias in node.names:
            if alias.name == "*":
                self.fail(node, "`import *` is not allowed; import the names you use")
            path = f"{rest}.{alias.name}" if rest else alias.name
            name = alias.asname or alias.name
            if root == "numpy" and not rest and alias.name in NUMPY_SUBMODULES:
                self.bind_module(node, name, "numpy", alias.name)
                continue
            if path not in MODULE_ALLOWED[root]:
                self.fail(node, self.attribute_reason(root, path))
            self.check_binding_name(node, name)
            self.bound.add(name)

    def bind_module(self, node: ast.AST, name: str, module: str, prefix: str) -> None:
        self.check_binding_name(node, name)
        self.modules[name] = (module, prefix)
        self.bound.add(name)

    def check_binding_name(self, node: ast.AST, name: str) -> None:
        if name.startswith("__"):
            self.fail(node, "names that start with `__` are not allowed")
        if name in FORBIDDEN_NAMES:
            self.fail(node, f"`{name}` may not be used in reward programs: {FORBIDDEN_NAMES[name]}")

    @staticmethod
    def attribute_reason(module: str, path: str) -> str:
        for part in path.split("."):
            if part in FORBIDDEN_ATTRIBUTES:
                return f"{module}.{path} is not allowed: {FORBIDDEN_ATTRIBUTES[part]}"
        if module == "numpy" and path.split(".")[0] == "random":
            return "numpy.random is not allowed: a reward must be a deterministic function of its inputs"
        if module == "numpy" and path in NUMPY_SUBMODULES:
            return f"numpy.{path} can only be used as numpy.{path}.<function>"
        return f"{module}.{path} is not on the list of {module} functions a reward may use"

    # -- generic traversal
    def generic_visit(self, node: ast.AST) -> None:
        if type(node) not in _ALLOWED_NODES:
            name = type(node).__name__
            self.fail(node, _NODE_REASONS.get(name, f"`{name}` syntax is not allowed in reward programs"))
        super().generic_visit(node)

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self.check_binding_name(node, node.name)
        self.bound.add(node.name)
        for deco in node.decorator_list:
            self.visit(deco)
        self.visit_arguments(node.args)
        for stmt in node.body:
            self.visit(stmt)
        # annotations are stripped before compiling, so they are never checked or run

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self.visit_arguments(node.args)
        self.visit(node.body)

    def visit_arguments(self, args: ast.arguments) -> None:
        for a in [*args.posonlyargs, *args.args, *args.kwonlyargs, args.vararg, args.kwarg]:
            if a is not None:
                self.check_binding_name(a, a.arg)
                self.bound.add(a.arg)
        for default in [*args.defaults, *[d for d in args.kw_defaults if d is not None]]:
            self.visit(default)

    def visit_AnnAssign(self, node: ast.AnnAssign) -> None:
        self.visit(node.target)
        if node.value is not None:
            self.visit(node.value)

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> None:
        if node.name:
            self.check_binding_name(node, node.name)
            self.bound.add(node.name)
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        pass  # checked up front

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        pass

    def visit_Nonlocal(self, node: ast.Nonlocal) -> None:
        for name in node.names:
            self.check_binding_name(node, name)
            self.bound.add(name)

    def visit_MatchAs(self, node: ast.MatchAs) -> None:
        if node.name:
            self.check_binding_name(node, node.name)
            self.bound.add(node.name)
        self.generic_visit(node)

    def visit_MatchStar(self, node: ast.MatchStar) -> None:
        if node.name:
            self.check_binding_name(node, node.name)
            self.bound.add(node.name)

    def visit_MatchMapping(self, node: ast.MatchMapping) -> None:
        if node.rest:
            self.check_binding_name(node, node.rest)
            self.bound.add(node.rest)
        self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> None:
        name = node.id
        if name.startswith("__"):
            self.fail(node, "names that start with `__` are not allowed")
        if name in FORBIDDEN_NAMES:
            self.fail(node, f"`{name}` may not be used in reward programs: {FORBIDDEN_NAMES[name]}")
        if name in self.modules:
            if isinstance(node.ctx, ast.Load):
                self.fail(node, f"the module `{name}` can only be used as `{name}.<function>`, not as a value")
            self.fail(node, f"`{name}` names a module and may not be reassigned or deleted")
        if isinstance(node.ctx, ast.Load):
            self.loaded.setdefault(name, node)
        else:
            self.bound.add(name)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if not isinstance(node.ctx, ast.Load):
            self.fail(node, "assigning to or deleting attributes is not allowed in reward programs")
        parts = []
        base: ast.AST = node
        while isinstance(base, ast.Attribute):
            attr = base.attr
            if attr.startswith("_"):
                self.fail(node, "attributes that start with `_` are not allowed")
            parts.append(attr)
            base = base.value
        parts.reverse()
        if isinstance(base, ast.Name) and base.id in self.modules:
            module, prefix = self.modules[base.id]
            path = ".".join([prefix, *parts] if prefix else parts)
            allowed = MODULE_ALLOWED[module]
            head, _, last = path.rpartition(".")
            if path in allowed or (module == "numpy" and head in allowed and last in _UFUNC_METHODS):
                return
            self.fail(node, self.attribute_reason(module, path))
        if node.attr in FORBIDDEN_ATTRIBUTES:
            self.fail(node, f"`.{node.attr}` is not allowed: {FORBIDDEN_ATTRIBUTES[node.attr]}")
        self.visit(node.value)

    # -- names that nothing defines
    def check_names(self) -> None:
        known = self.bound | SAFE_BUILTIN_NAMES | set(self.modules)
        for name, node in self.loaded.items():
            if name in known:
                continue
            if hasattr(builtins, name):
                self.fail(node, f"`{name}` is not available to reward programs; use numpy, math and basic builtins")
            self.fail(node, f"`{name}` is not defined anywhere in the program")


# -------------------------------------------------------------------------------------- signature


def _check_signature(tree: ast.Module, source: str, accepted: Mapping[str, str], task_name: str) -> tuple[str, ...]:
    defs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == FUNCTION_NAME]
    checker = _Checker(source)
    if not defs:
        raise RewardError(
            f"the program defines no top-level `def {FUNCTION_NAME}(...)`; define it at the top level",
            stage="validate",
        )
    fn = defs[-1]
    args = fn.args
    if args.vararg or args.kwarg or args.kwonlyargs:
        checker.fail(fn, f"{FUNCTION_NAME} must take plain named arguments (no `*args`, `**kwargs` or keyword-only)")
    names = [a.arg for a in [*args.posonlyargs, *args.args]]
    choices = ", ".join(_describe_inputs(accepted))
    if not names:
        checker.fail(fn, f"{FUNCTION_NAME} takes no arguments; it must take some of the inputs of {task_name}: {choices}")
    for a in [*args.posonlyargs, *args.args]:
        if a.arg not in accepted:
            checker.fail(
                a, f"`{a.arg}` is not a reward input of {task_name}; {FUNCTION_NAME} may take any of: {choices}"
            )
    _check_returns(fn, checker)
    return tuple(names)


def _describe_inputs(accepted: Mapping[str, str]) -> list[str]:
    out = []
    for arg, key in accepted.items():
        if arg == key:
            out.append(f"{arg} (or {OBS_ALIAS})" if arg == "observation" and accepted.get(OBS_ALIAS) == arg else arg)
    return out


def _own_returns(fn: ast.FunctionDef) -> list[ast.Return]:
    """Return statements of ``fn`` itself, not of functions nested in it."""
    found: list[ast.Return] = []
    stack: list[ast.AST] = list(fn.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        if isinstance(node, ast.Return):
            found.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return found


def _check_returns(fn: ast.FunctionDef, checker: _Checker) -> None:
    returns = _own_returns(fn)
    if not returns:
        checker.fail(fn, f"{FUNCTION_NAME} never returns; it must end with `return reward, components`")
    for ret in returns:
        value = ret.value
        if value is None:
            checker.fail(ret, "every return must give `(reward, components)`")
        if isinstance(value, (ast.Tuple, ast.List)) and not any(isinstance(e, ast.Starred) for e in value.elts):
            if len(value.elts) != 2:
                checker.fail(ret, f"returns {len(value.elts)} values; it must return `(reward, components)`")
            second = value.elts[1]
            if isinstance(second, (ast.Constant, ast.List, ast.Tuple, ast.Set, ast.JoinedStr)) and not (
                isinstance(second, ast.Constant) and second.value is None
            ):
                checker.fail(ret, "the second value returned must be a dict of named components")
        elif isinstance(value, (ast.Constant, ast.Dict, ast.JoinedStr, ast.Compare, ast.BinOp, ast.UnaryOp)):
            checker.fail(ret, "returns a single value; it must return `(reward, components)`")
