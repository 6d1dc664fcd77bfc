"""No import cycle anywhere in `src/qlearn`, counting imports inside functions.

The graph is built with `ast` from the source files: an edge for every `import` and `from ... import`
(module level or inside a function, relative imports resolved). `from P import name` is an edge to
`P.name` when that is a module, and always to `P` (running P's `__init__` is importing it). A
lazy package `__init__` that loads names with `importlib.import_module` gets an edge to every
qlearn module named by a string constant in that file.

The rule: the CLI (`qlearn.cli` and its modules, `qlearn.cli_*` while they exist) may import
anything, nothing else may import the CLI, and the rest of the graph is acyclic.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def modules(src: Path = SRC, package: str = "qlearn") -> dict[str, Path]:
    """Dotted module name -> its file, packages by their `__init__.py`."""
    found = {}
    for file in (src / package).rglob("*.py"):
        parts = list(file.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = file
    return found


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module `name` starts with (an attribute of a module counts as the module)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_edges(known: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the qlearn modules it imports anywhere in its file."""
    edges = {name: set() for name in known}
    for name, file in known.items():
        is_package = file.name == "__init__.py"
        base = name if is_package else name.rpartition(".")[0]
        tree = ast.parse(file.read_text())
        targets: list[str] = []
        lazy = False
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    up = base.split(".")[: len(base.split(".")) - (node.level - 1)]
                    root = ".".join(up + ([node.module] if node.module else []))
                else:
                    root = node.module or ""
                targets += [root] + [f"{root}.{alias.name}" for alias in node.names]
                lazy = lazy or root == "qlearn._lazy"  # its lazy_names imports the modules a table names
            elif isinstance(node, ast.Attribute) and node.attr == "import_module":
                lazy = True
        if lazy:
            targets += [node.value for node in ast.walk(tree)
                        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in known]
        for target in targets:
            resolved = _resolve(target, known)
            if resolved and resolved != name:
                edges[name].add(resolved)
    return edges


def is_cli(name: str) -> bool:
    return name == "qlearn.cli" or name.startswith(("qlearn.cli.", "qlearn.cli_"))


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for start in edges:
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_planted_cycle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(edges) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_graph_sees_function_level_and_relative_imports(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from pkg.sub import b\n")
    (package / "sub" / "b.py").write_text("from .. import a\n")
    edges = import_edges(modules(tmp_path, "pkg"))
    assert "pkg.sub.b" in edges["pkg.a"] and "pkg.a" in edges["pkg.sub.b"]
    assert cycles(edges) == [["pkg.a", "pkg.sub.b"]]


def test_nothing_outside_the_cli_imports_the_cli():
    edges = import_edges(modules())
    upward = sorted(f"{name} -> {target}" for name, targets in edges.items() if not is_cli(name)
                    for target in targets if is_cli(target))
    assert upward == []


def test_src_qlearn_has_no_import_cycle_outside_the_cli():
    edges = import_edges(modules())
    below_cli = {name: {t for t in targets if not is_cli(t)} for name, targets in edges.items() if not is_cli(name)}
    assert len(below_cli) > 50  # the whole package was read
    found = cycles(below_cli)
    assert found == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("package", ["qlearn.training", "qlearn.agents"])
def test_lazy_packages_point_at_their_modules(package):
    """The lazy `__init__`s' edges are real: each names modules the graph knows."""
    edges = import_edges(modules())
    assert any(target.startswith(package + ".") for target in edges[package])
