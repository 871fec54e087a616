"""The offline designer: evolution operators on the reward program's syntax tree, no LLM needed.

It exists so that every part of FORGE can be run and tested on a laptop with no model server, and
so a run has a cheap, deterministic baseline designer. It understands the shape most reward
programs share (and that the starter rewards are written in):

    <named temperatures, weights and intermediate terms>
    reward = w1 * term1 + w2 * term2 - ...          # an additive total (or sum(components.values()))
    components = {"name1": term1, ...}
    return reward, components

and works on anything else too, more coarsely:

* **mutation** rescales one temperature or one weight by a log-normal factor, or, when the total is
  additive, re-weights one term or drops one term together with its components;
* **crossover** keeps a random subset of the additive terms of each parent, scales each parent's
  share by a mixing weight and merges the components; programs whose total is not additive (or
  that return early) are blended whole, each wrapped in a local function;
* **generation 0** draws the task's starter rewards in a seeded order (mutated copies once they are
  used up, so ``n`` proposals are always distinct).

Each result is unparsed with :func:`ast.unparse` and must pass the reward package's check (static
validation, and by default the trial run) before it is returned; a draw that fails is discarded
and another one made. The same seed, parent and task always give the same output.
"""

from __future__ import annotations

import ast
import copy
import logging
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from forge.designers.base import ParentInfo, Proposal, UsageCounter, check_count, empty_usage, stable_hash
from forge.designers.checks import Checker, checker_for, reward_error_types
from forge.errors import ForgeError
from forge.rewards.parsing import parse
from forge.tasks.spec import TaskSpec

log = logging.getLogger(__name__)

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


def _is_number(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant):
        return isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _is_number(node.operand)
    return False


def _number(node: ast.AST) -> float:
    if isinstance(node, ast.Constant):
        return float(node.value)
    assert isinstance(node, ast.UnaryOp)
    value = _number(node.operand)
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


def _stored_names(nodes: Iterable[ast.AST]) -> set[str]:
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


def _single_name_target(stmt: ast.stmt) -> str | None:
    if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name):
        return stmt.targets[0].id
    if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and stmt.value is not None:
        return stmt.target.id
    return None


def _loads_in(stmts: Sequence[ast.stmt], name: str) -> int:
    return sum(1 for s in stmts for n in ast.walk(s) if isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Load))


def parse_program(source: str) -> Program:
    """Split a reward module into the parts the operators edit (see :class:`Program`)."""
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
    removed: set[int] = set()
    stored_per = [_stored_names([s]) for s in pre]

    # ---- components
    comps: list[tuple[str, ast.expr]] | None = None
    comps_name = "components"
    dict_index: int | None = None
    if isinstance(comps_node, ast.Dict):
        comps = _dict_entries(comps_node)
    elif isinstance(comps_node, ast.Name) and comps_node.id not in params:
        comps_name = comps_node.id
        stores = [i for i, names in enumerate(stored_per) if comps_name in names]
        if len(stores) == 1 and _single_name_target(pre[stores[0]]) == comps_name:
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
    # ---- total
    terms: list[Term] | None = None
    reward_name = "reward"
    total_indices: list[int] = []
    if isinstance(reward_node, ast.Name) and reward_node.id not in params:
        reward_name = reward_node.id
        idx = [i for i, names in enumerate(stored_per) if reward_name in names]
        if idx and _single_name_target(pre[idx[0]]) == reward_name and all(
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


def _not_reassigned(pre: list[ast.stmt], start: int, exprs: Sequence[ast.expr], moved: set[int]) -> bool:
    """Moving ``exprs`` from statement ``start`` to the end is safe if nothing they read is stored later."""
    read = set().union(*(_names(e, ast.Load) for e in exprs)) if exprs else set()
    later = [s for j, s in enumerate(pre) if j > start and j not in moved]
    return not (read & _stored_names(later))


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


# ====================================================================== code generation


def _sum_terms(terms: Sequence[Term]) -> ast.expr:
    if not terms:
        raise NoSite("no term left in the total")
    first = terms[0]
    acc: ast.expr = ast.UnaryOp(ast.USub(), first.expr) if first.negative else first.expr
    for term in terms[1:]:
        acc = ast.BinOp(acc, ast.Sub() if term.negative else ast.Add(), term.expr)
    return acc


def _assign(name: str, value: ast.expr) -> ast.Assign:
    return ast.Assign(targets=[ast.Name(name, ast.Store())], value=value, lineno=0)


def _const(value: float) -> ast.expr:
    value = float(value)
    return ast.UnaryOp(ast.USub(), ast.Constant(-value)) if value < 0 else ast.Constant(value)


def round_sig(value: float, digits: int = 4) -> float:
    if value == 0 or not math.isfinite(value):
        return value
    return float(f"{value:.{digits}g}")


def rebuild(program: Program) -> str:
    """Unparse a structured program: its kept statements, then the total, components and return."""
    body = list(program.pre)
    if program.structured:
        assert program.terms is not None and program.comps is not None
        body.append(_assign(program.reward_name, _sum_terms(program.terms)))
        body.append(_assign(program.comps_name, ast.Dict(
            keys=[ast.Constant(k) for k, _ in program.comps], values=[v for _, v in program.comps]
        )))
        body.append(ast.Return(ast.Tuple([ast.Name(program.reward_name, ast.Load()), ast.Name(program.comps_name, ast.Load())], ast.Load())))
    body = _drop_dead(body)
    read = {n.id for s in body for n in ast.walk(s) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
    if program.docstring is not None:
        body.insert(0, program.docstring)
    func = copy.copy(program.func)
    func.body = body
    used_args = [a for a in func.args.args if a.arg in read]
    if used_args and len(used_args) < len(func.args.args):  # an input nothing reads any more
        func.args = ast.arguments(posonlyargs=[], args=used_args, vararg=None, kwonlyargs=[], kw_defaults=[], kwarg=None, defaults=[])
    return unparse_module(program.module_stmts, func, program.module_doc)


def unparse_module(module_stmts: Sequence[ast.stmt], func: ast.FunctionDef, doc: str | None = None) -> str:
    """Docstring, imports, other module statements, then the function, with PEP 8 blank lines."""
    imports = [s for s in module_stmts if isinstance(s, (ast.Import, ast.ImportFrom))]
    others = [s for s in module_stmts if not isinstance(s, (ast.Import, ast.ImportFrom))]
    seen: set[str] = set()
    import_lines = []
    for s in imports:
        text = ast.unparse(s)
        if text not in seen:
            seen.add(text)
            import_lines.append(text)
    blocks = []
    if doc is not None:
        blocks.append(f'"""{doc}"""' if '"""' not in doc and not doc.endswith('"') and "\\" not in doc else ast.unparse(ast.Expr(ast.Constant(doc))))
    if import_lines:
        blocks.append("\n".join(import_lines))
    blocks += [ast.unparse(ast.fix_missing_locations(s)) for s in others]
    blocks.append(ast.unparse(ast.fix_missing_locations(ast.Module([func], []))))
    return "\n\n\n".join(b for b in blocks if b) + "\n"


def _drop_dead(body: list[ast.stmt]) -> list[ast.stmt]:
    """Remove top-level assignments to names nothing later reads (left over after a drop or merge).

    One backward pass: a statement is kept if it is not a plain assignment or if a kept statement
    after it reads one of its targets; chains of dead assignments therefore go in the same pass.
    """
    live: set[str] = set()
    kept: list[ast.stmt] = []
    for stmt in reversed(body):
        targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target] if isinstance(stmt, ast.AnnAssign) else None
        if targets is not None and all(isinstance(t, ast.Name) for t in targets):
            if not any(t.id in live for t in targets):  # type: ignore[attr-defined]
                continue
        kept.append(stmt)
        for node in ast.walk(stmt):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
                live.add(node.id)
            elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                live.add(node.target.id)
    kept.reverse()
    return kept


# ====================================================================== edit sites


@dataclass
class Site:
    """A number the operators may rescale: a named constant's value or a literal factor."""

    kind: str  # "temperature" or "weight"
    label: str
    holder: ast.AST
    attr: str  # attribute of holder that holds the number node

    @property
    def node(self) -> ast.expr:
        return getattr(self.holder, self.attr)

    @property
    def value(self) -> float:
        return _number(self.node)

    def set(self, value: float) -> None:
        setattr(self.holder, self.attr, _const(value))


def _named_constants(stmts: Sequence[ast.stmt]) -> dict[str, ast.Assign | ast.AnnAssign]:
    """Names assigned exactly once, to a plain number, anywhere in ``stmts``."""
    found: dict[str, ast.Assign | ast.AnnAssign] = {}
    stores: Counter[str] = Counter()
    for s in stmts:
        for node in ast.walk(s):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                stores[node.id] += 1
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                name = _single_name_target(node)
                if name and node.value is not None and _is_number(node.value):
                    found[name] = node
    return {n: a for n, a in found.items() if stores[n] == 1}


def _load_counts(stmts: Sequence[ast.AST]) -> Counter[str]:
    counts: Counter[str] = Counter()
    for s in stmts:
        for node in ast.walk(s):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
                counts[node.id] += 1
    return counts


def constant_sites(stmts: Sequence[ast.stmt]) -> list[Site]:
    sites = []
    for name, assign in _named_constants(stmts).items():
        value = _number(assign.value)  # type: ignore[arg-type]
        if value == 0:
            continue
        if TEMPERATURE_NAME.search(name):
            sites.append(Site("temperature", name, assign, "value"))
        elif WEIGHT_NAME.search(name):
            sites.append(Site("weight", name, assign, "value"))
    return sites


def factor_sites(stmts: Sequence[ast.stmt]) -> list[Site]:
    """Numeric literals multiplied into something (``0.1 * x``), outside indexing."""
    sites = []
    for s in stmts:
        for node in ast.walk(s):
            if isinstance(node, ast.Subscript):
                continue
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
                for attr in ("left", "right"):
                    child = getattr(node, attr)
                    if _is_number(child) and _number(child) not in (0.0, 1.0, -1.0):
                        sites.append(Site("weight", f"factor {ast.unparse(child)} in `{ast.unparse(node)[:60]}`", node, attr))
    return sites


def _mult_factors(expr: ast.expr) -> list[tuple[ast.BinOp, str]]:
    """(holder, attr) of each factor of a product chain ``a * b * c``."""
    out: list[tuple[ast.BinOp, str]] = []
    if isinstance(expr, ast.BinOp) and isinstance(expr.op, ast.Mult):
        for attr in ("left", "right"):
            child = getattr(expr, attr)
            if isinstance(child, ast.BinOp) and isinstance(child.op, ast.Mult):
                out += _mult_factors(child)
            else:
                out.append((expr, attr))
    return out


def scale_term(
    program: Program, index: int, factor: float,
    constants: dict[str, ast.Assign | ast.AnnAssign] | None = None, loads: Counter[str] | None = None,
) -> str:
    """Multiply one term by ``factor``: fold into its literal or its private named weight, else wrap.

    ``constants`` and ``loads`` may be passed in when many terms of one program are scaled, since
    scaling changes neither which names are constants nor how often each is read.
    """
    assert program.terms is not None
    term = program.terms[index]
    if constants is None:
        constants = _named_constants(program.pre)
    if loads is None:
        loads = _load_counts(program.pre + [ast.Expr(t.expr) for t in program.terms] + [ast.Expr(v) for _, v in program.comps or []])
    for holder, attr in _mult_factors(term.expr):
        child = getattr(holder, attr)
        if _is_number(child):
            old = _number(child)
            setattr(holder, attr, _const(round_sig(old * factor)))
            return f"{old:g} -> {round_sig(old * factor):g}"
    for holder, attr in _mult_factors(term.expr):
        child = getattr(holder, attr)
        if isinstance(child, ast.Name) and child.id in constants and loads[child.id] == 1:
            assign = constants[child.id]
            old = _number(assign.value)  # type: ignore[arg-type]
            assign.value = _const(round_sig(old * factor))
            return f"{child.id} {old:g} -> {round_sig(old * factor):g}"
    term.expr = ast.BinOp(_const(round_sig(factor)), ast.Mult(), term.expr)
    return f"x{round_sig(factor):g}"


# ====================================================================== operators


def lognormal(rng: np.random.Generator, sigma: float) -> float:
    """A factor exp(N(0, sigma)) kept away from 1 so that a mutation always changes something."""
    while True:
        factor = float(np.exp(rng.normal(0.0, sigma)))
        if abs(factor - 1.0) >= 0.05:
            return factor


def _term_label(term: Term) -> str:
    if term.keys:
        return "/".join(term.keys)
    return ast.unparse(term.expr)[:50]



def _rescale_one(sites: list, kind: str, rng: np.random.Generator, sigma: float) -> str:
    """Multiply one randomly chosen constant by a log-normal factor; return what was done."""
    site = sites[int(rng.integers(len(sites)))]
    old = site.value
    new = round_sig(old * lognormal(rng, sigma))
    site.set(new)
    return f"rescaled {kind} {site.label} from {old:g} to {new:g}"

def mutate_source(source: str, rng: np.random.Generator, sigma: float = 0.5) -> tuple[str, str]:
    """One mutation of ``source``: ``(new source, what was done)``. Raises :class:`NoSite`."""
    program = parse_program(source)
    structured = program.structured
    ops = ["temperature", "weight", "drop"]
    probs = np.array([0.4, 0.4, 0.2])
    order = list(rng.choice(ops, size=3, replace=False, p=probs))
    for op in order:
        if op == "temperature":
            sites = [s for s in constant_sites(program.pre) if s.kind == "temperature"]
            if not sites:
                continue
            what = _rescale_one(sites, "temperature", rng, sigma)
            break
        if op == "weight":
            if structured and program.terms:
                i = int(rng.integers(len(program.terms)))
                factor = lognormal(rng, sigma)
                change = scale_term(program, i, factor)
                what = f"re-weighted term {_term_label(program.terms[i])} by x{factor:.3g} ({change})"
                break
            sites = [s for s in constant_sites(program.pre) if s.kind == "weight"] or factor_sites(program.pre)
            if not sites:
                continue
            what = _rescale_one(sites, "weight", rng, sigma)
            break
        if op == "drop":
            if not structured or not program.terms or len(program.terms) < 2:
                continue
            i = int(rng.integers(len(program.terms)))
            dropped = program.terms.pop(i)
            kept_keys = {k for t in program.terms for k in t.keys}
            assert program.comps is not None
            program.comps = [(k, v) for k, v in program.comps if k not in dropped.keys or k in kept_keys]
            what = f"dropped term {_term_label(dropped)}"
            break
    else:
        raise NoSite("the program has no temperature, weight or separable term to change")
    new_source = rebuild(program) if structured else unparse_module(program.module_stmts, _with_body(program), program.module_doc)
    return new_source, what


def _with_body(program: Program) -> ast.FunctionDef:
    func = copy.copy(program.func)
    func.body = ([program.docstring] if program.docstring is not None else []) + list(program.pre)
    return func


# ---------------------------------------------------------------- crossover


class _Renamer(ast.NodeTransformer):
    def __init__(self, mapping: dict[str, str]) -> None:
        self.mapping = mapping

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in self.mapping:
            return ast.copy_location(ast.Name(self.mapping[node.id], node.ctx), node)
        return node

    def visit_arg(self, node: ast.arg) -> ast.AST:
        if node.arg in self.mapping:
            node.arg = self.mapping[node.arg]
        return node

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.AST:
        if node.name in self.mapping:
            node.name = self.mapping[node.name]
        self.generic_visit(node)
        return node


def _fresh(base: str, used: set[str]) -> str:
    name, k = base, 2
    while name in used:
        name = f"{base}_{k}"
        k += 1
    used.add(name)
    return name


def _all_names(program: Program) -> set[str]:
    nodes: list[ast.AST] = [*program.module_stmts, program.func]
    return {n.id for x in nodes for n in ast.walk(x) if isinstance(n, ast.Name)} | _stored_names(nodes)


def _isolate(program: Program, taken: set[str], suffix: str, canonical: dict[str, str]) -> Program:
    """Rename ``program``'s own names that clash with ``taken``, map parameter aliases to
    ``canonical`` and give parameters the program reassigns a private copy, so two bodies can run one
    after the other in one function without seeing each other's variables. Edits ``program`` in
    place: callers pass freshly parsed programs (re-parsing is far cheaper than deep copies)."""
    params = program.params
    mapping: dict[str, str] = {}
    used = set(taken) | _all_names(program)
    imports = {
        (a.asname or a.name).split(".")[0]
        for s in program.module_stmts if isinstance(s, (ast.Import, ast.ImportFrom)) for a in s.names
    }
    stored = _stored_names([*program.module_stmts, *program.pre]) - imports
    for p in params:
        target = canonical.get(p, p)
        if target != p:
            mapping[p] = target
    prelude: list[ast.stmt] = []
    for p in params:
        if p in stored:  # the body reassigns its input: work on a private copy
            private = _fresh(f"{p}_{suffix}", used)
            prelude.append(_assign(private, ast.Name(canonical.get(p, p), ast.Load())))
            mapping[p] = private
    for name in sorted(stored - set(params)):
        if name in taken:
            mapping[name] = _fresh(f"{name}_{suffix}", used)
    if not mapping:
        return program
    renamer = _Renamer(mapping)
    program.module_stmts = [renamer.visit(s) for s in program.module_stmts]
    program.pre = [renamer.visit(s) for s in program.pre]
    if program.terms is not None:
        for t in program.terms:
            t.expr = renamer.visit(t.expr)
    if program.comps is not None:
        program.comps = [(k, renamer.visit(v)) for k, v in program.comps]
    program.reward_name = mapping.get(program.reward_name, program.reward_name)
    program.comps_name = mapping.get(program.comps_name, program.comps_name)
    program.pre = prelude + program.pre
    new_args = []
    for a in program.func.args.args:
        name = canonical.get(a.arg, a.arg)
        new_args.append(ast.arg(name, a.annotation))
    program.func = copy.copy(program.func)
    program.func.args = ast.arguments(posonlyargs=[], args=new_args, vararg=None, kwonlyargs=[], kw_defaults=[], kwarg=None, defaults=[])
    return program


def _canonical_params(task: TaskSpec, a: Program, b: Program) -> dict[str, str]:
    """Map B's observation alias to A's, so a merged program takes the observation only once."""
    mapping: dict[str, str] = {}
    a_alias = [p for p in a.params if p in OBSERVATION_ALIASES]
    if a_alias:
        for p in b.params:
            if p in OBSERVATION_ALIASES and p != a_alias[0]:
                mapping[p] = a_alias[0]
    return mapping


def _merged_args(task: TaskSpec, a: Program, b: Program, canonical: dict[str, str] | None = None) -> ast.arguments:
    """A's and B's parameters (B's renamed through ``canonical``), in the task's input order."""
    order = {name: i for i, name in enumerate(task.reward_input_names)}
    order.setdefault("obs", order.get("observation", -1))
    canonical = canonical or {}
    args: dict[str, ast.arg] = {}
    for prog, names in ((a, {}), (b, canonical)):
        for arg in prog.func.args.args:
            name = names.get(arg.arg, arg.arg)
            args.setdefault(name, ast.arg(name, arg.annotation))
    ordered = sorted(args.values(), key=lambda x: order.get(x.arg, len(order)))
    return ast.arguments(posonlyargs=[], args=ordered, vararg=None, kwonlyargs=[], kw_defaults=[], kwarg=None, defaults=[])


def _pick(rng: np.random.Generator, count: int) -> list[int]:
    """A random non-empty subset of range(count), each kept with probability 1/2, in order."""
    keep = [i for i in range(count) if rng.random() < 0.5]
    return keep or [int(rng.integers(count))]


def crossover_sources(task: TaskSpec, source_a: str, source_b: str, rng: np.random.Generator) -> tuple[str, str]:
    """Merge two programs (A is the fitter one): ``(new source, what was done)``."""
    a, b = parse_program(source_a), parse_program(source_b)
    mix_a = round(float(rng.uniform(0.35, 0.75)), 3)
    mix_b = round(1.0 - mix_a, 3)
    if a.structured and b.structured:
        return _merge_terms(task, a, b, rng, mix_a, mix_b)
    return _blend(task, a, b, mix_a, mix_b)


def _merge_terms(
    task: TaskSpec, a: Program, b: Program, rng: np.random.Generator, mix_a: float, mix_b: float
) -> tuple[str, str]:
    assert a.terms is not None and b.terms is not None and a.comps is not None and b.comps is not None
    canonical = _canonical_params(task, a, b)
    a = _isolate(a, set(), "a", {})
    taken = _all_names(a) | {a.reward_name, a.comps_name}
    b = _isolate(b, taken, "b", canonical)
    assert a.terms is not None and b.terms is not None and a.comps is not None and b.comps is not None
    pick_a, pick_b = _pick(rng, len(a.terms)), _pick(rng, len(b.terms))
    merged = Program(
        module_stmts=a.module_stmts + b.module_stmts,
        func=copy.copy(a.func),
        pre=a.pre + [s for s in b.pre],
        terms=[a.terms[i] for i in pick_a] + [b.terms[i] for i in pick_b],
        comps=[],
        reward_name=a.reward_name,
        comps_name=a.comps_name,
        early_return=False,
        docstring=a.docstring,
        module_doc=a.module_doc,
    )
    merged.func.args = _merged_args(task, a, b)
    constants = _named_constants(merged.pre)
    loads = _load_counts(
        merged.pre + [ast.Expr(t.expr) for t in merged.terms]  # type: ignore[union-attr]
        + [ast.Expr(v) for _, v in a.comps + b.comps]
    )
    for j in range(len(pick_a)):
        scale_term(merged, j, mix_a, constants, loads)
    for j in range(len(pick_a), len(pick_a) + len(pick_b)):
        scale_term(merged, j, mix_b, constants, loads)
    keys_a = {k for i in pick_a for k in a.terms[i].keys}
    keys_b = {k for i in pick_b for k in b.terms[i].keys}
    used_keys: set[str] = set()
    comps: list[tuple[str, ast.expr]] = []
    for key, value in a.comps:
        if key in keys_a or not any(key in t.keys for t in a.terms):
            comps.append((key, value))
            used_keys.add(key)
    renamed_keys: dict[str, str] = {}
    for key, value in b.comps:
        if key in keys_b:
            new_key = _fresh(f"{key}_b", used_keys) if key in used_keys else key
            used_keys.add(new_key)
            renamed_keys[key] = new_key
            comps.append((new_key, value))
    for t in merged.terms[len(pick_a):]:  # type: ignore[index]
        t.keys = tuple(renamed_keys.get(k, k) for k in t.keys)
    merged.comps = comps
    label_a = ", ".join(_term_label(a.terms[i]) for i in pick_a)
    label_b = ", ".join(_term_label(b.terms[i]) for i in pick_b)
    what = f"merged terms [{label_a}] of parent A (x{mix_a:g}) with [{label_b}] of parent B (x{mix_b:g})"
    return rebuild(merged), what


def _blend(task: TaskSpec, a: Program, b: Program, mix_a: float, mix_b: float) -> tuple[str, str]:
    """Whole-program blend: each parent's body becomes a local function; the total mixes their
    rewards and the components of both are kept (B's renamed on clashes)."""
    canonical = _canonical_params(task, a, b)
    args = _merged_args(task, a, b, canonical)
    used = _all_names(a) | _all_names(b) | {"reward", "components"}
    returns = a.func.returns
    parts = []
    for prog, tag in ((a, "a"), (b, "b")):
        inner = prog.func  # freshly parsed: safe to edit
        inner.name = _fresh(f"parent_{tag}", used)
        inner.returns = None
        inner.decorator_list = []
        parts.append((inner, prog))
    names = {tag: (_fresh(f"reward_{tag}", used), _fresh(f"components_{tag}", used)) for tag in "ab"}
    weight_a, weight_b = _fresh("parent_a_weight", used), _fresh("parent_b_weight", used)
    key, value, reward, components = _fresh("key", used), _fresh("value", used), _fresh("reward", used), _fresh("components", used)
    body: list[ast.stmt] = [parts[0][0], parts[1][0]]
    for (inner, prog), tag in zip(parts, "ab"):
        call_args = [ast.Name(canonical.get(p, p) if tag == "b" else p, ast.Load()) for p in prog.params]
        body.append(ast.Assign(
            targets=[ast.Tuple([ast.Name(names[tag][0], ast.Store()), ast.Name(names[tag][1], ast.Store())], ast.Store())],
            value=ast.Call(ast.Name(inner.name, ast.Load()), call_args, []), lineno=0,
        ))
    text = (
        f"{weight_a} = {mix_a!r}\n{weight_b} = {mix_b!r}\n"
        f"{reward} = {weight_a} * {names['a'][0]} + {weight_b} * {names['b'][0]}\n"
        f"{components} = dict({names['a'][1]})\n"
        f"for {key}, {value} in {names['b'][1]}.items():\n"
        f"    {components}[{key} + '_b' if {key} in {components} else {key}] = {value}\n"
        f"return ({reward}, {components})\n"
    )
    body += parse(text).body
    func = ast.FunctionDef(name=FUNCTION, args=args, body=body, decorator_list=[], returns=returns, type_params=[], lineno=0)
    module = a.module_stmts + b.module_stmts
    return unparse_module(module, func, a.module_doc), f"blended parent A (x{mix_a:g}) and parent B (x{mix_b:g}) as whole programs"


# ====================================================================== the designer


def load_starters(task: TaskSpec) -> list[tuple[str, str]]:
    """``(file stem, source)`` of the task's starter rewards, in file-name order."""
    folder = task.starter_dir
    files = sorted(folder.glob("*.py")) if folder is not None and folder.is_dir() else []
    if not files:
        where = str(folder) if folder is not None else "its data folder"
        raise ForgeError(
            f"task {task.name!r} has no starter rewards in {where}; add .py files with compute_reward there "
            "or use the LLM designer (--designer llm)"
        )
    return [(f.stem, f.read_text(encoding="utf-8")) for f in files]


def _header(text: str) -> str:
    return "\n".join(f"# {line}" if line else "#" for line in text.splitlines()) + "\n"


def _strip_header(source: str) -> str:
    lines = source.splitlines(keepends=True)
    i = 0
    while i < len(lines) and lines[i].startswith("# forge"):
        i += 1
    return "".join(lines[i:])


@dataclass
class MutationDesigner:
    """The offline designer (see the module docstring). ``trial=False`` skips the child-process
    trial (static validation only), for callers that trial later or tests that make hundreds."""

    trial: bool = True
    sigma: float = 0.5
    max_draws: int = 25
    checker: Checker | None = None
    name: str = "mutate"
    usage: UsageCounter = field(default_factory=UsageCounter)

    def _check(self, source: str, task: TaskSpec) -> str:
        checker = self.checker if self.checker is not None else checker_for(self.trial)
        return checker(source, task)

    def initial(self, task: TaskSpec, n: int, seed: int) -> list[Proposal]:
        n = check_count(n)
        starters = load_starters(task)
        rng = np.random.default_rng([stable_hash("forge-initial", task.name) & 0xFFFFFFFF, int(seed) & 0xFFFFFFFF])
        order: list[int] = []
        while len(order) < n:
            order += list(rng.permutation(len(starters)))
        proposals: list[Proposal] = []
        seen: set[str] = set()
        for i, idx in enumerate(order[:n]):
            stem, text = starters[idx]
            if i < len(starters):
                proposal = self._accept(task, text, f"starter reward {stem!r} from the task's library", "initial", (), seen)
            else:
                parent = ParentInfo(id=f"starter:{stem}", source=text)
                proposal = self._derive(task, [parent], "initial", seed, i, seen, prefix=f"starter {stem!r}, then ")
                proposal.parents = ()
            proposals.append(proposal)
        return proposals

    def mutate(self, task: TaskSpec, parent: ParentInfo, n: int, seed: int) -> list[Proposal]:
        seen: set[str] = {_strip_header(parent.source).strip()}
        return [self._derive(task, [parent], "mutate", seed, i, seen) for i in range(check_count(n))]

    def crossover(self, task: TaskSpec, parents: Sequence[ParentInfo], n: int, seed: int) -> list[Proposal]:
        if len(parents) < 2:
            raise ValueError(f"crossover needs at least two parents, got {len(parents)}")
        seen: set[str] = {_strip_header(p.source).strip() for p in parents}
        return [self._derive(task, list(parents), "crossover", seed, i, seen) for i in range(check_count(n))]

    # ------------------------------------------------------------ internals

    def _accept(self, task: TaskSpec, source: str, rationale: str, operator: str, parents: tuple[str, ...], seen: set[str]) -> Proposal:
        try:
            accepted = self._check(source, task)
        except reward_error_types() as exc:
            return Proposal("", rationale, operator, usage=empty_usage(), error=f"starter rejected: {exc}", parents=parents)
        seen.add(_strip_header(accepted).strip())
        return Proposal(accepted, rationale, operator, usage=empty_usage(), parents=parents)

    def _derive(
        self, task: TaskSpec, parents: list[ParentInfo], operator: str, seed: int, index: int, seen: set[str], prefix: str = ""
    ) -> Proposal:
        ids = tuple(p.id for p in parents)
        key = "\x1e".join(_strip_header(p.source) for p in parents)
        rng = np.random.default_rng([
            stable_hash("forge-mutate", operator, key) & 0xFFFFFFFF, int(seed) & 0xFFFFFFFF, int(index),
        ])
        rejected = reward_error_types()
        last = "no draw was made"
        for _draw in range(self.max_draws):
            try:
                if operator == "crossover":
                    a, b = self._choose_pair(parents, rng)
                    source, what = crossover_sources(task, _strip_header(a.source), _strip_header(b.source), rng)
                    what = f"{what} (A = {a.id}, B = {b.id})"
                else:
                    source, what = mutate_source(_strip_header(parents[0].source), rng, self.sigma)
            except (NoSite, ForgeError, RecursionError, ValueError) as exc:
                last = str(exc)
                continue
            body = source.strip()
            if body in seen:
                last = "the draw repeated an existing program"
                continue
            rationale = prefix + what
            text = _header(f"forge {operator}: {rationale}") + source
            try:
                accepted = self._check(text, task)
            except rejected as exc:
                last = f"the result was rejected: {exc}"
                log.debug("offline %s draw rejected: %s", operator, exc)
                continue
            seen.add(body)
            return Proposal(accepted, rationale, operator, usage=empty_usage(), parents=ids)
        return Proposal(
            "", "", operator, usage=empty_usage(), parents=ids,
            error=f"no valid {operator} result in {self.max_draws} draws; the last failure: {last}",
        )

    @staticmethod
    def _choose_pair(parents: list[ParentInfo], rng: np.random.Generator) -> tuple[ParentInfo, ParentInfo]:
        """Two distinct parents; A (whose structure leads) is the fitter one when fitness is known."""
        i, j = (int(x) for x in rng.choice(len(parents), size=2, replace=False))
        a, b = parents[i], parents[j]
        fa = a.fitness if a.fitness is not None else -math.inf
        fb = b.fitness if b.fitness is not None else -math.inf
        if fb > fa:
            a, b = b, a
        return a, b
