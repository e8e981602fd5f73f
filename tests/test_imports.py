"""capjax's own modules import each other without a circle.

The graph is read from the sources (AST), so it costs no imports: an edge ``a -> b`` is an
``import capjax.b`` / ``from capjax.b import x`` / ``from capjax import b`` in ``a``, at
module level (run when ``a`` is imported) or inside a function (run when it is called),
the two checked separately. ``if TYPE_CHECKING:`` imports never run and are left out, and
so is the implicit import of a module's parent package (``from capjax.sweep.spec import x``
runs ``capjax/sweep/__init__.py`` too; every submodule does that, so it says nothing about
layering). Then every module is imported, to check that the graph names real modules.
"""

import ast
import importlib
from pathlib import Path

import pytest

import capjax

ROOT = Path(capjax.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for f in sorted(ROOT.rglob("*.py")):
        parts = ["capjax", *f.relative_to(ROOT).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


MODULES = _modules()


def _is_type_checking(node) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _targets(name: str, path: Path, node) -> set[str]:
    """The capjax modules an import statement names."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name.split(".")[0] == "capjax"}
    base = node.module or ""
    if node.level:  # relative: from the importing module's package
        pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        pkg = pkg[:len(pkg) - node.level + 1]
        base = ".".join(pkg + ([base] if base else []))
    if base.split(".")[0] != "capjax":
        return set()
    # `from capjax import sweep` names the module capjax.sweep; `from capjax.sweep import
    # run_sweep` names capjax.sweep
    return {f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names}


def import_graph(level: str) -> dict[str, set[str]]:
    """Module -> the capjax modules it imports at ``level`` ("module" or "function")."""
    graph = {}
    for name, path in MODULES.items():
        edges: set[str] = set()

        def visit(node, in_function):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and _is_type_checking(child):
                    for c in child.orelse:
                        visit(ast.Module(body=[c], type_ignores=[]), in_function)
                    continue
                inner = in_function or isinstance(
                    child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
                if isinstance(child, (ast.Import, ast.ImportFrom)) and \
                        inner == (level == "function"):
                    edges.update(_targets(name, path, child))
                visit(child, inner)

        visit(ast.parse(path.read_text()), False)
        graph[name] = {e for e in edges if e in MODULES and e != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_at_module_level():
    graph = import_graph("module")
    assert "capjax.sweep.spec" in graph["capjax.sweep.run"]  # the graph is read at all
    assert cycles(graph) == []


def test_no_import_circle_with_function_level_imports():
    """Late (function-level) imports break no circle either: with them added to the module
    level's, the graph stays acyclic (results and sweep, bench and profile once had one)."""
    module, late = import_graph("module"), import_graph("function")
    assert "capjax.sweep.spec" in late["capjax.results"]  # same_closed_loop's late import
    assert cycles({m: module[m] | late[m] for m in MODULES}) == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_every_module_imports(name):
    importlib.import_module(name)
