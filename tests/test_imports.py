"""The import graph of the project: no cycle between its modules, and perception never imports simval.

The graph is read from the source with ``ast``: module-level and function-level imports both count (a function-level
import is a dependency that only waits for its first call); imports under ``if TYPE_CHECKING:`` do not (they never
run). An edge goes to the module that is imported: ``from simval.world import World`` to the package
``simval.world``, ``from simval.world.world import World`` to ``simval.world.world`` (whose package runs first, but
does not depend on it).
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("simval", "perception")


def module_names(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted module name -> source file of every module under the ``packages`` folders of ``root``."""
    out = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(node: ast.AST):
    """Every Import / ImportFrom below ``node``, skipping the bodies of ``if TYPE_CHECKING:`` (not their else)."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.Import | ast.ImportFrom):
            yield child
        elif isinstance(child, ast.If) and _is_type_checking(child.test):
            for other in child.orelse:
                yield from _import_nodes(ast.Module(body=[other], type_ignores=[]))
        else:
            yield from _import_nodes(child)


def _project_module(name: str, known: set[str]) -> str | None:
    """The longest prefix of ``name`` that is a project module (None outside the project)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in known:
            return prefix
    return None


def imports_of(source: str, module: str, is_package: bool, known: set[str]) -> set[str]:
    """Project modules that ``module`` (its ``source``) imports."""
    out = set()
    for node in _import_nodes(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            base = node.module or ""
            if node.level:
                anchor = module.split(".") if is_package else module.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import sub` imports the submodule pkg.sub; `from pkg import name` the package
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for name in names:
            target = _project_module(name, known)
            if target is not None and target != module:
                out.add(target)
    return out


def import_graph(root: Path = REPO, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the project modules it imports."""
    files = module_names(root, packages)
    known = set(files)
    return {m: imports_of(p.read_text(encoding="utf-8"), m, p.name == "__init__.py", known) for m, p in files.items()}


def tangles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module, sorted (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(components)


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One shortest cycle (``[a, b, ..., a]``) through each tangle."""
    return [_cycle_through(graph, c) for c in tangles(graph)]


def _cycle_through(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest path from the component's first module back to itself, inside the component."""
    start, members = component[0], set(component)
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if w not in previous:
                    previous[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start} in {component}")


def test_no_import_cycle_between_project_modules():
    graph = import_graph()
    report = [
        f"{' -> '.join(_cycle_through(graph, c))}  (cycles tie {len(c)} modules: {', '.join(c)})"
        for c in tangles(graph)
    ]
    assert not report, "import cycles:\n" + "\n".join(report)


def test_perception_never_imports_simval():
    graph = import_graph()
    bad = sorted(f"{m} -> {t}" for m, targets in graph.items() if m.startswith("perception") for t in targets)
    bad = [e for e in bad if e.split(" -> ")[1].split(".")[0] == "simval"]
    assert not bad, "perception imports simval:\n" + "\n".join(bad)


def test_graph_covers_the_project():
    graph = import_graph()
    assert "simval.world.world" in graph and "perception.pipeline" in graph
    assert "simval.world.physics" in graph["simval.world.world"]


# ---------------------------------------------------------------------------------------------------------------------
# the checker itself, on a small synthetic project


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_checker_finds_a_synthetic_cycle_and_names_it(tmp_path):
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "from pkg.b import f\n",
            "pkg/b.py": "def f():\n    from pkg import c\n",  # function-level imports count
            "pkg/c.py": "from . import a\n",  # relative
            "pkg/d.py": "import os\nimport pkg.a\n",  # imports into the cycle, not part of it
        },
    )
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.c"} and graph["pkg.c"] == {"pkg.a"}
    assert graph["pkg.d"] == {"pkg.a"}
    assert find_cycles(graph) == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]


def test_checker_ignores_type_checking_imports_and_accepts_layers(tmp_path):
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "from pkg.low import x\n",  # a package re-exporting its submodules is no cycle
            "pkg/low.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.high import y\nx = 1\n",
            "pkg/high.py": "import typing\nfrom pkg import low\nif typing.TYPE_CHECKING:\n    pass\nelse:\n    y = 2\n",
            "pkg/sub/__init__.py": "from ..low import x\n",
        },
    )
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.low"] == set() and graph["pkg.high"] == {"pkg.low"} and graph["pkg.sub"] == {"pkg.low"}
    assert find_cycles(graph) == []
    graph["pkg.low"].add("pkg.high")  # the same import at run time would close a cycle
    assert find_cycles(graph) == [["pkg.high", "pkg.low", "pkg.high"]]
