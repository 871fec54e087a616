"""The packages import one way only (docs/architecture.md): no module imports a package listed after
its own, no chain of imports leads from a module or a package back to itself, and no module grows
past 500 lines. The command line, ``forge.cli``, is the top layer: it may import anything and nothing
imports it."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import forge

ROOT = Path(forge.__file__).parent
# the order of docs/architecture.md; equal ranks may not import each other
RANK = {"errors": 0, "device": 1, "fields": 1, "io": 1, "numbers": 0, "software": 0, "stopping": 0, "tasks": 2, "rewards": 3, "designers": 4, "prior": 4, "adapt": 5,
        "execution": 6, "testing": 6, "evolution": 7, "experiment": 8, "studies": 9, "report": 10, "bootstrap": 11,
        "quickstart": 12, "cli": 13}
MAX_LINES = 500


def module_imports() -> dict[str, set[str]]:
    """Every FORGE module and the FORGE modules it imports, at the top or inside functions."""
    names = {}
    for f in ROOT.rglob("*.py"):
        if "data" in f.relative_to(ROOT).parts:  # reward programs shipped as data, not code of the package
            continue
        parts = ("forge", *f.relative_to(ROOT).with_suffix("").parts)
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    edges: dict[str, set[str]] = defaultdict(set)
    for name, f in names.items():
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            edges[name].update(t for t in targets if t in names and t != name)
    return {n: edges.get(n, set()) for n in names}


def package(module: str) -> str:
    return module.split(".")[1] if "." in module else "forge"


def test_every_package_has_a_rank():
    top = {package(m) for m in module_imports()} - {"forge"}
    assert top <= set(RANK), f"add {sorted(top - set(RANK))} to RANK and to docs/architecture.md"


def test_no_module_imports_a_later_package():
    upward = []
    for module, targets in module_imports().items():
        if package(module) == "forge":
            continue
        for target in targets:
            a, b = package(module), package(target)
            if a != b and b != "forge" and RANK[b] >= RANK[a]:
                upward.append(f"{module} -> {target}")
    assert not upward, "imports against the package order:\n" + "\n".join(sorted(upward))


def test_no_import_cycles_between_modules():
    edges = module_imports()
    # a package's __init__ re-exports its modules; an edge into one's own package __init__ is not a cycle
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in edges.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)



def test_no_import_cycles_between_packages():
    """A package that imports another which (through any of its modules) imports it back is one
    tangle, even when no single chain of modules loops."""
    graph: dict[str, set[str]] = defaultdict(set)
    for module, targets in module_imports().items():
        a = package(module)
        graph[a].update(b for b in map(package, targets) if b not in (a, "forge"))
    cycles = []
    for start in sorted(graph):
        seen, todo = set(), list(graph[start])
        while todo:
            p = todo.pop()
            if p == start:
                cycles.append(start)
                break
            if p not in seen:
                seen.add(p)
                todo.extend(graph.get(p, ()))
    assert not cycles, f"packages on an import cycle: {cycles}"


def test_no_module_is_over_the_line_limit():
    long = {str(f.relative_to(ROOT)): n for f in ROOT.rglob("*.py") if "data" not in f.relative_to(ROOT).parts
            and (n := len(f.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines (split them by job): {long}"
