"""Reward programs as syntax trees: the shape the offline operators understand, and back to source.

Most reward programs (and every starter reward) share one shape::

    <named temperatures, weights and intermediate terms>
    reward = w1 * term1 + w2 * term2 - ...          # an additive total (or sum(components.values()))
    components = {"name1": term1, ...}
    return reward, components

:func:`parse_program` splits a module into that shape (a :class:`Program` of additive
:class:`Term` objects and named components) when it can, and marks it opaque when it cannot;
:mod:`forge.designers.program_text` turns an edited program back into source. Nothing here
draws random numbers: the operators in :mod:`forge.designers.mutation` and
:mod:`forge.designers.crossover` decide what to change.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from typing import Iterable, Sequence

from forge.errors import ForgeError
from forge.rewards.parsing import parse

FUNCTION = "compute_reward"
TEMPERATURE_NAME = re.compile(r"(temp|tau|sigma)", re.I)
WEIGHT_NAME = re.compile(r"(weight|coef|scale|gain|bonus|penalty|^w_|_w$|^w\d*$|^k_)", re.I)
OBSERVATION_ALIASES = ("observation", "obs")


class NoSite(Exception):
    """This operator has nothing to act on in this program (try another operator or draw)."""


# ====================================================================== analysis


@dataclass
class Term:
    """One additive term of the total reward: ``(-1 if negative) * expr``, carrying component keys."""

    expr: ast.expr
    negative: bool = False
    keys: tuple[str, ...] = ()


@dataclass
class Program:
    """A reward module split into the parts the operators edit.

    ``terms``/``comps`` are ``None`` when the total or the components could not be decomposed; the
    program is then "opaque" and only literal rescaling and whole-program blending apply.
    """

    module_stmts: list[ast.stmt]          # everything at module level except compute_reward
    func: ast.FunctionDef
    pre: list[ast.stmt]                   # the function body minus the statements rebuilt at the end
    terms: list[Term] | None
    comps: list[tuple[str, ast.expr]] | None
    reward_name: str
    comps_name: str
    early_return: bool
    docstring: ast.stmt | None = None
    module_doc: str | None = None

    @property
    def params(self) -> list[str]:
        return [a.arg for a in self.func.args.args]

    @property
    def structured(self) -> bool:
        return self.terms is not None and self.comps is not None and not self.early_return


def is_number(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant):
        return isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return is_number(node.operand)
    return False


def number_value(node: ast.AST) -> float:
    if isinstance(node, ast.Constant):
        return float(node.value)
    assert isinstance(node, ast.UnaryOp)
    value = number_value(node.operand)
    return -value if isinstance(node.op, ast.USub) else value


def _walk_local(node: ast.AST) -> Iterable[ast.AST]:
    """``ast.walk`` that does not enter nested functions or lambdas (their returns are their own)."""
    stack = [node]
    while stack:
        current = stack.pop()
        yield current
        for child in ast.iter_child_nodes(current):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            stack.append(child)


def _names(node: ast.AST, ctx: type | None = None) -> set[str]:
    found = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and (ctx is None or isinstance(sub.ctx, ctx)):
            found.add(sub.id)
    return found


def stored_names(nodes: Iterable[ast.AST]) -> set[str]:
    found: set[str] = set()
    for node in nodes:
        for sub in ast.walk(node):
            if isinstance(sub, ast.Name) and isinstance(sub.ctx, (ast.Store, ast.Del)):
                found.add(sub.id)
            elif isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                found.add(sub.name)
            elif isinstance(sub, ast.arg):
                found.add(sub.arg)
            elif isinstance(sub, (ast.Import, ast.ImportFrom)):
                for alias in sub.names:
                    found.add((alias.asname or alias.name).split(".")[0])
    return found


def _split_sum(expr: ast.expr, negative: bool = False) -> list[Term]:
    if isinstance(expr, ast.BinOp) and isinstance(expr.op, (ast.Add, ast.Sub)):
        left = _split_sum(expr.left, negative)
        right = _split_sum(expr.right, negative ^ isinstance(expr.op, ast.Sub))
        return left + right
    if isinstance(expr, ast.UnaryOp) and isinstance(expr.op, ast.USub):
        return _split_sum(expr.operand, not negative)
    return [Term(expr, negative)]


def _is_sum_of_values(expr: ast.expr, comps_name: str) -> bool:
    """``sum(c.values())``, ``sum(list(c.values()))``, ``np.sum(list(c.values()))`` and friends."""
    if not isinstance(expr, ast.Call) or len(expr.args) != 1 or expr.keywords:
        return False
    fn = expr.func
    is_sum = (isinstance(fn, ast.Name) and fn.id == "sum") or (
        isinstance(fn, ast.Attribute) and fn.attr == "sum" and isinstance(fn.value, ast.Name)
    )
    if not is_sum:
        return False
    arg = expr.args[0]
    if isinstance(arg, ast.Call) and isinstance(arg.func, ast.Name) and arg.func.id in ("list", "tuple") and len(arg.args) == 1:
        arg = arg.args[0]
    return (
        isinstance(arg, ast.Call)
        and isinstance(arg.func, ast.Attribute)
        and arg.func.attr == "values"
        and isinstance(arg.func.value, ast.Name)
        and arg.func.value.id == comps_name
        and not arg.args
    )


def single_name_target(stmt: ast.stmt) -> str | None:
    if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name):
        return stmt.targets[0].id
    if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and stmt.value is not None:
        return stmt.target.id
    return None


def _loads_in(stmts: Sequence[ast.stmt], name: str) -> int:
    return sum(1 for s in stmts for n in ast.walk(s) if isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Load))


def parse_program(source: str) -> Program:
    """Split a reward module into the parts the operators edit (see :class:`Program`).

    The final ``return total, components`` is taken apart when both halves can be: the components
    dict (a literal, or a name assigned a literal once and then filled by ``d["k"] = v``), and the
    total (an expression, or a name assigned once and then grown by ``+=``/``-=``) as signed terms.
    Anything this does not model leaves the program opaque: its body is kept as written.
    """
    module_stmts, func, body, docstring, module_doc = _split_module(source)
    returns = [n for s in body for n in _walk_local(s) if isinstance(n, ast.Return)]
    final = body[-1] if body else None
    well_ended = (
        isinstance(final, ast.Return)
        and isinstance(final.value, ast.Tuple)
        and len(final.value.elts) == 2
        and not any(isinstance(e, ast.Starred) for e in final.value.elts)
    )
    early = any(r is not final for r in returns) or not well_ended
    program = Program(module_stmts, func, body, None, None, "reward", "components", early, docstring, module_doc)
    if not well_ended or early:
        return program
    assert isinstance(final, ast.Return) and isinstance(final.value, ast.Tuple)
    reward_node, comps_node = final.value.elts
    pre = body[:-1]
    params = set(program.params)
    stored_per = [stored_names([s]) for s in pre]
    comps, comps_name, dict_index, removed = _components_of(pre, comps_node, params, stored_per)
    terms, reward_name, total_indices = _total_of(pre, reward_node, params, stored_per)
    if terms is not None and comps is not None and len(terms) == 1 and _is_sum_of_values(terms[0].expr, comps_name):
        terms = [Term(value, False, (key,)) for key, value in comps]
    elif terms is not None and any(comps_name in _names(t.expr, ast.Load) for t in terms):
        terms = None  # the total reads the dict in some way we do not model
    if comps is not None and dict_index is not None:
        consumed = set(total_indices) if terms is not None else set()  # the total itself may read the dict
        others = [s for j, s in enumerate(pre) if j not in removed and j not in consumed]
        if _loads_in(others, comps_name):
            comps = None  # the dict is read (e.g. .update) elsewhere: leave it alone
            removed = set()
    moved = removed | set(total_indices)
    if terms is not None and total_indices:
        if not _not_reassigned(pre, total_indices[0], [t.expr for t in terms], moved):
            terms = None
    if comps is not None and removed:
        if not _not_reassigned(pre, min(removed), [v for _, v in comps], moved):
            comps = None
    if terms is None:
        moved -= set(total_indices)
    if comps is None:
        moved -= removed
    if terms is not None and comps is not None:
        _associate(terms, comps)
    program.pre = [s for j, s in enumerate(pre) if j not in moved]
    program.terms, program.comps = terms, comps
    program.reward_name, program.comps_name = reward_name, comps_name
    if terms is None or comps is None:
        # Opaque: keep the original body and return untouched.
        program.pre = body
        program.terms, program.comps = None, None
    return program


def _split_module(source: str) -> tuple[list[ast.stmt], ast.FunctionDef, list[ast.stmt], ast.stmt | None, str | None]:
    """(module statements other than the reward function and the module docstring, the last
    ``compute_reward``, its body without its docstring, that docstring statement, the module docstring)."""
    try:
        module = parse(source)
    except SyntaxError as exc:
        raise ForgeError(f"reward source does not parse: {exc.msg} (line {exc.lineno})") from None
    funcs = [s for s in module.body if isinstance(s, ast.FunctionDef) and s.name == FUNCTION]
    if not funcs:
        raise ForgeError(f"reward source defines no {FUNCTION} function")
    func = funcs[-1]
    module_stmts = [s for s in module.body if s is not func and not (isinstance(s, ast.FunctionDef) and s.name == FUNCTION)]
    module_doc = ast.get_docstring(module, clean=False)
    if module_doc is not None:
        module_stmts = module_stmts[1:]
    body = list(func.body)
    docstring = None
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        docstring = body.pop(0)
    return module_stmts, func, body, docstring, module_doc


def _components_of(pre: list[ast.stmt], comps_node: ast.expr, params: set[str], stored_per: list[set[str]]
                   ) -> tuple[list[tuple[str, ast.expr]] | None, str, int | None, set[int]]:
    """The returned components as (key, expression) entries, the dict's name, the index of the
    statement that assigns it (None for a literal in the return) and the statements that build it."""
    comps: list[tuple[str, ast.expr]] | None = None
    comps_name = "components"
    dict_index: int | None = None
    removed: set[int] = set()
    if isinstance(comps_node, ast.Dict):
        comps = _dict_entries(comps_node)
    elif isinstance(comps_node, ast.Name) and comps_node.id not in params:
        comps_name = comps_node.id
        stores = [i for i, names in enumerate(stored_per) if comps_name in names]
        if len(stores) == 1 and single_name_target(pre[stores[0]]) == comps_name:
            value = pre[stores[0]].value  # type: ignore[union-attr]
            entries = _dict_entries(value) if isinstance(value, ast.Dict) else None
            dict_index = stores[0]
            extra: list[int] = []
            for i in range(dict_index + 1, len(pre)):
                s = pre[i]
                if (
                    isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.targets[0], ast.Subscript)
                    and isinstance(s.targets[0].value, ast.Name) and s.targets[0].value.id == comps_name
                    and isinstance(s.targets[0].slice, ast.Constant) and isinstance(s.targets[0].slice.value, str)
                    and entries is not None
                ):
                    entries.append((s.targets[0].slice.value, s.value))
                    extra.append(i)
            if entries is not None:
                comps = entries
                removed |= {dict_index, *extra}
    return comps, comps_name, dict_index, removed


def _total_of(pre: list[ast.stmt], reward_node: ast.expr, params: set[str], stored_per: list[set[str]]
              ) -> tuple[list[Term] | None, str, list[int]]:
    """The returned total as signed terms (None when it is not a sum we can take apart), its name and
    the statements that assign and grow it."""
    terms: list[Term] | None = None
    reward_name = "reward"
    total_indices: list[int] = []
    if isinstance(reward_node, ast.Name) and reward_node.id not in params:
        reward_name = reward_node.id
        idx = [i for i, names in enumerate(stored_per) if reward_name in names]
        if idx and single_name_target(pre[idx[0]]) == reward_name and all(
            isinstance(pre[i], ast.AugAssign) and isinstance(pre[i].target, ast.Name)  # type: ignore[attr-defined]
            and isinstance(pre[i].op, (ast.Add, ast.Sub)) for i in idx[1:]  # type: ignore[attr-defined]
        ):
            first = pre[idx[0]]
            found = _split_sum(first.value)  # type: ignore[union-attr]
            for i in idx[1:]:
                aug = pre[i]
                found += _split_sum(aug.value, isinstance(aug.op, ast.Sub))  # type: ignore[attr-defined]
            others = [s for j, s in enumerate(pre) if j not in idx]
            if _loads_in(others, reward_name) == 0 and not any(reward_name in _names(t.expr, ast.Load) for t in found):
                terms, total_indices = found, idx
    elif not isinstance(reward_node, ast.Name):
        terms = _split_sum(reward_node)
    return terms, reward_name, total_indices


def _not_reassigned(pre: list[ast.stmt], start: int, exprs: Sequence[ast.expr], moved: set[int]) -> bool:
    """Moving ``exprs`` from statement ``start`` to the end is safe if nothing they read is stored later."""
    read = set().union(*(_names(e, ast.Load) for e in exprs)) if exprs else set()
    later = [s for j, s in enumerate(pre) if j > start and j not in moved]
    return not (read & stored_names(later))


def _dict_entries(node: ast.Dict) -> list[tuple[str, ast.expr]] | None:
    entries = []
    for k, v in zip(node.keys, node.values):
        if not (isinstance(k, ast.Constant) and isinstance(k.value, str)):
            return None
        entries.append((k.value, v))
    return entries


def _associate(terms: list[Term], comps: list[tuple[str, ast.expr]]) -> None:
    """Tie each component to the terms that carry it (by variable name or by identical expression)."""
    for term in terms:
        if term.keys:
            continue
        loads = _names(term.expr, ast.Load)
        dumps = {ast.dump(n) for n in ast.walk(term.expr)}
        keys = []
        for key, value in comps:
            if isinstance(value, ast.Name) and value.id in loads:
                keys.append(key)
            elif not isinstance(value, ast.Name) and ast.dump(value) in dumps:
                keys.append(key)
        term.keys = tuple(keys)
