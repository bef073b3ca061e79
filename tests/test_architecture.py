"""The house's shape: the core imports no task package, the library no CLI, and no import cycles.

Imports are read from the source (module level and inside functions alike, so a lazy import
counts); only ``if TYPE_CHECKING:`` blocks are left out, since they never run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "soaprl"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, modules: set[str]) -> set[str]:
    """soaprl modules that ``path`` imports (a name imported from a package counts as its
    submodule when one exists, else as the package)."""
    tree = ast.parse(path.read_text())
    me = _module_name(path)
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "soaprl":
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = me.split(".") if is_pkg else me.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.split(".")[0] == "soaprl":
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
                found.update(subs or [target])
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return {m for m in found if m in modules and m != me}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    paths = [p for p in PACKAGE.rglob("*.py")]
    modules = {_module_name(p) for p in paths}
    return {_module_name(p): _imports(p, modules) for p in paths}


def _is_task_package(module: str) -> bool:
    return module.startswith("soaprl.tasks.") or module == "soaprl.tasks"


def test_the_core_imports_no_task_package(graph):
    # One exception: the package face reads soaprl.tasks' table of gymnasium ids (strings),
    # and that module imports no task package (checked below).
    bad = sorted(
        f"{m} -> {dep}"
        for m, deps in graph.items()
        if not _is_task_package(m)
        for dep in deps
        if _is_task_package(dep) and (m, dep) != ("soaprl", "soaprl.tasks")
    )
    assert not bad, "core modules import task packages:\n" + "\n".join(bad)
    assert not graph["soaprl.tasks"], graph["soaprl.tasks"]


def test_the_library_does_not_import_the_cli(graph):
    bad = sorted(
        f"{m} -> {dep}"
        for m, deps in graph.items()
        if not m.startswith("soaprl.cli") and m != "soaprl.__main__"
        for dep in deps
        if dep.startswith("soaprl.cli")
    )
    assert not bad, "library modules import the CLI:\n" + "\n".join(bad)


def test_the_core_does_not_import_the_study_server(graph):
    # The server sits above the core like the CLI: only the CLI (its `serve` command) may use it.
    bad = sorted(
        f"{m} -> {dep}"
        for m, deps in graph.items()
        if not m.startswith(("soaprl.server", "soaprl.cli"))
        for dep in deps
        if dep.startswith("soaprl.server")
    )
    assert not bad, "core modules import the study server:\n" + "\n".join(bad)
    assert "soaprl.teaching" in graph["soaprl.server.live"]  # the graph sees the server


def test_no_import_cycles(graph):
    # Tarjan's strongly connected components; any component of two or more is a cycle.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def strongconnect(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strongconnect(w)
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
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_graph_sees_real_imports(graph):
    # Guard against a parser that finds nothing (which would pass every test above).
    assert "soaprl.task" in graph["soaprl.teaching"]
    assert "soaprl.tasks.cartpole.physics" in graph["soaprl.tasks.cartpole.env"]
