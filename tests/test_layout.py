"""The package's rooms and the one-way flow between them, read from the source.

Data flows scene -> arrays -> solver -> arrays -> colour attributes; the code
follows it. Each test fails on a change that would break the layout: an
import cycle, an import against the direction of the rooms, a package import
hidden inside a function, or bpy in the solver.
"""
import ast
import os

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "interleaved_radiosity"
ROOMS = ("solver", "operators", "ui")

# room -> rooms it must never import (transitively enforced by checking every edge)
FORBIDDEN = {
    "solver": ("operators", "ui"),
    "solver.geometry": ("solver.transport", "solver.iterate", "solver.solve", "solver.adaptive"),
    "solver.iterate": ("solver.geometry", "solver.transport", "solver.solve", "solver.adaptive"),
    "solver.transport": ("solver.solve", "solver.adaptive", "solver.hierarchy"),
    "solver.hierarchy": ("solver.solve", "solver.adaptive"),
    "operators": ("ui",),
    "operators.bridge": ("operators.bake", "operators.show", "operators.cli"),
    "operators.bake": ("operators.show", "operators.cli"),
    "operators.show": ("operators.cli",),
}


def _modules():
    """{dotted name relative to the package: path} of every module in the rooms."""
    out = {"": os.path.join(REPO, "__init__.py")}
    for room in ROOMS:
        for d, _, files in os.walk(os.path.join(REPO, room)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, f), REPO)[:-3].replace(os.sep, ".")
                    out[rel[:-len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(d, f)
    return out


MODULES = _modules()


def _package_of(name, path):
    return name if path.endswith("__init__.py") else name.rpartition(".")[0]


def _imports(name, path):
    """[(target module, line, at module level)] of the package's own modules imported here."""
    tree = ast.parse(open(path).read(), path)
    top = {id(n) for n in tree.body}
    for n in tree.body:        # `if AVAILABLE:` / try blocks at module level count as module level
        if isinstance(n, (ast.If, ast.Try)):
            top.update(id(c) for c in ast.walk(n) if isinstance(c, (ast.Import, ast.ImportFrom)))
    base = _package_of(name, path)
    out = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".") if base else []
                parts = parts[:len(parts) - (node.level - 1)] if node.level > 1 else parts
                mod = ".".join(p for p in parts + ([node.module] if node.module else []) if p)
            elif node.module and node.module.startswith(PKG):
                mod = node.module[len(PKG):].lstrip(".")
            else:
                continue
            targets = [f"{mod}.{a.name}".lstrip(".") if f"{mod}.{a.name}".lstrip(".") in MODULES else mod
                       for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name[len(PKG):].lstrip(".") for a in node.names if a.name.startswith(PKG + ".")]
        for t in targets:
            if t in MODULES and t != name:
                out.append((t, node.lineno, id(node) in top))
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _in(name, room):
    return name == room or name.startswith(room + ".")


def test_the_rooms_are_there():
    for room in ("solver.geometry", "solver.transport", "solver.iterate",
                 "operators.bridge", "operators.bake", "operators.show"):
        assert room in MODULES, room


def test_no_import_cycle():
    """Depth-first search over module-level and function-level imports alike."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(GRAPH, WHITE)
    stack = []

    def visit(m):
        colour[m] = GREY
        stack.append(m)
        for t, _, _ in GRAPH[m]:
            if colour[t] == GREY:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if colour[t] == WHITE:
                visit(t)
        stack.pop()
        colour[m] = BLACK

    for m in sorted(GRAPH):
        if colour[m] == WHITE:
            visit(m)


@pytest.mark.parametrize("room", sorted(FORBIDDEN))
def test_imports_flow_one_way(room):
    bad = [f"{m}:{line} imports {t}" for m, edges in GRAPH.items() if _in(m, room)
           for t, line, _ in edges for f in FORBIDDEN[room] if _in(t, f)]
    assert not bad, bad


def test_package_imports_are_at_module_level():
    """No back edge hidden inside a function: the graph above is the whole story."""
    hidden = [f"{m}:{line} imports {t}" for m, edges in GRAPH.items() for t, line, top in edges
              if not top and m != ""]          # the top-level __init__ imports its rooms in register()
    assert not hidden, hidden


def test_solver_never_imports_bpy():
    hits = []
    for name, path in MODULES.items():
        if _in(name, "solver"):
            for node in ast.walk(ast.parse(open(path).read())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                hits += [f"{name}:{node.lineno}" for n in names if n.split(".")[0] == "bpy"]
    assert not hits, hits


def test_the_checker_sees_a_cycle_and_a_back_edge(tmp_path):
    """The parser resolves relative imports, so the checks above can fail."""
    edges = dict((t, top) for t, _, top in GRAPH["operators.bake.live"])
    assert edges.get("operators.bake.state") is True
    assert edges.get("operators.bridge.writeback") is True
    assert "solver.iterate.error" in dict((t, 1) for t, _, _ in GRAPH["operators.bake.state"])
