"""The import graph of uqdrill/, read from the code (ast, nothing imported): no import circle between
modules (at import time), no private name imported across packages, and the physics one package
beside stats/, study/, store/ and report/ that imports none of them (docs/architecture.md).

A package is ``uqdrill.<first component>`` (``uqdrill.physics``, ``uqdrill.study``, ...); a private
name starts with one underscore (a module ``_x`` or a name ``_x``). Imports under
``if TYPE_CHECKING:`` are not made at run time and are not counted.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import uqdrill

ROOT = Path(uqdrill.__file__).resolve().parent
STOCHASTIC = ("uqdrill.stats", "uqdrill.study", "uqdrill.store", "uqdrill.report", "uqdrill.cli")


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        if "__pycache__" in p.parts:
            continue
        parts = ["uqdrill", *p.relative_to(ROOT).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _target(mod: str, node: ast.ImportFrom) -> str | None:
    if not node.level:
        return node.module
    base = mod.split(".") if MODULES[mod].name == "__init__.py" else mod.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(mod: str, at_import_time: bool) -> list[tuple[str, str | None]]:
    """(module imported, name taken from it or None) of ``mod``: all of them, or only those made at import
    time (module level, not in a function or class body, not under TYPE_CHECKING)."""
    tree = ast.parse(MODULES[mod].read_text())
    out: list[tuple[str, str | None]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                continue
            if at_import_time and isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(child, ast.Import):
                out.extend((a.name, None) for a in child.names if a.name.startswith("uqdrill"))
            elif isinstance(child, ast.ImportFrom):
                tgt = _target(mod, child)
                if tgt and tgt.startswith("uqdrill"):
                    out.extend((tgt, a.name) for a in child.names)
            visit(child)

    visit(tree)
    return out


def _package(mod: str) -> str:
    return ".".join(mod.split(".")[:2])


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_the_graph_sees_the_modules():
    assert {"uqdrill.study.runner", "uqdrill.physics.integrate.newmark", "uqdrill.store.writer"} <= set(MODULES)
    assert ("uqdrill.store.rules", "IntervalFamily") in _imports("uqdrill.stats.estimators", at_import_time=True)


def test_no_private_name_is_imported_across_packages():
    bad = []
    for mod in MODULES:
        for tgt, name in _imports(mod, at_import_time=False):
            if _package(tgt) == _package(mod):
                continue
            if any(_private(part) for part in tgt.split(".")) or (name and _private(name)):
                bad.append(f"{mod} imports {tgt}{'.' + name if name else ''}")
    assert not bad, "private names imported across packages:\n" + "\n".join(sorted(bad))


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for mod in MODULES:
        out = edges.setdefault(mod, set())
        for tgt, name in _imports(mod, at_import_time=True):
            sub = f"{tgt}.{name}" if name else None
            out.add(sub if sub in MODULES else tgt)
        out.discard(mod)
    return edges


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in edges:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
    return comps


def test_the_circle_finder_finds_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_between_modules():
    circles = _circles(_edges())
    assert not circles, "import circles (at import time): " + "; ".join(" <-> ".join(c) for c in circles)


@pytest.mark.parametrize("at_import_time", [True, False], ids=["at-import", "anywhere"])
def test_the_physics_imports_nothing_of_the_stochastic_side(at_import_time):
    bad = [f"{mod} imports {tgt}" for mod in MODULES if _package(mod) == "uqdrill.physics"
           for tgt, _ in _imports(mod, at_import_time) if _package(tgt) in STOCHASTIC]
    assert not bad, "\n".join(bad)
