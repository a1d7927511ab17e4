"""The package's layers, read from the real import graph (every import statement, function-local
ones included): dependencies point one way, nothing imports the CLI, no import cycles, and only
the SUMO layer's bridge imports libsumo/TraCI."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "levelk_sumo"

# bottom to top; a module may import its own layer and the layers below it
LAYERS = [
    {
        "levelk_sumo.errors",
        "levelk_sumo.schema",
        "levelk_sumo.config",
        "levelk_sumo.training_config",
        "levelk_sumo.resources",
        "levelk_sumo.rules",
        "levelk_sumo.experiments",
    },
    {"levelk_sumo.sim"},
    {"levelk_sumo.sumo"},
    {"levelk_sumo.agents"},
    {"levelk_sumo.envs"},
    {"levelk_sumo.evaluation"},
    {"levelk_sumo.training"},
    {"levelk_sumo.performance"},
    {"levelk_sumo.reporting"},
    {"levelk_sumo.cli"},
]


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(path: Path, known: set[str]) -> set[str]:
    """The levelk_sumo modules ``path`` imports anywhere in its body (``from a import b`` counts
    as ``a.b`` when that is a module, else as ``a``)."""
    tree = ast.parse(path.read_text())
    own = module_name(path)
    package = own if path.name == "__init__.py" else own.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base)
    return {m for m in found if m in known and m != own}


def layer_of(module: str) -> int | None:
    for rank, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    return None


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports_of(path, set(mods)) for name, path in mods.items()}


def test_every_module_has_a_layer(graph):
    assert [m for m in graph if m != "levelk_sumo" and layer_of(m) is None] == []


def test_dependencies_point_down(graph):
    upward = [
        f"{m} -> {d}"
        for m, deps in graph.items()
        if m != "levelk_sumo"
        for d in deps
        if d != "levelk_sumo" and layer_of(d) > layer_of(m)
    ]
    assert upward == []


def test_nothing_imports_the_cli(graph):
    assert [
        m
        for m, deps in graph.items()
        if not m.startswith("levelk_sumo.cli") and any(d.startswith("levelk_sumo.cli") for d in deps)
    ] == []


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles(graph):
    assert find_cycles(graph) == []


def test_the_cycle_check_sees_cycles():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_function_local_imports_are_edges():
    known = {"levelk_sumo.cli", "levelk_sumo.cli.app", "levelk_sumo.sim.dynamics"}
    path = PACKAGE / "sim" / "dynamics.py"
    assert imports_of(path, known) == set()  # the kernels import no CLI
    text = "def f():\n    from levelk_sumo.cli import app\n"
    tree_edges = {
        f"{n.module}.{a.name}"
        for n in ast.walk(ast.parse(text))
        if isinstance(n, ast.ImportFrom)
        for a in n.names
    }
    assert tree_edges & known == {"levelk_sumo.cli.app"}


def imported_packages(path: Path) -> set[str]:
    """The top-level packages ``path`` imports anywhere in its body (``import a.b``, ``from a.b import c``: a)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append(node.module or "")
    return {n.split(".")[0] for n in names}


def test_only_the_bridge_imports_libsumo_or_traci():
    users = [name for name, path in modules().items() if imported_packages(path) & {"libsumo", "traci"}]
    assert sorted(set(users)) == ["levelk_sumo.sumo.bridge"]


def test_the_simulation_kernels_need_neither_sumo_nor_torch():
    for path in (PACKAGE / "sim").rglob("*.py"):
        assert not imported_packages(path) & {"libsumo", "traci", "sumolib", "torch", "stable_baselines3"}, (
            path
        )


def test_only_the_bridge_calls_sumo():
    """Beyond the imports: no module but the bridge reaches into a bridge's libsumo/TraCI handle."""
    users = [
        name
        for name, path in modules().items()
        if name != "levelk_sumo.sumo.bridge" and "._api" in path.read_text()
    ]
    assert users == []
