"""The import graph: layers import only downwards, nothing imports a CLI module, no cycles.

Read from the source with ``ast`` (every ``import``, also those inside functions); nothing is
imported or run. The layers are docs/architecture.md's, lowest first.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "equigrasp"

# Top-level units of the package, lowest layer first. A module may import its own unit and any
# unit of a lower layer; units of one layer do not import each other, except the surfaces.
LAYERS = (
    ("errors",),
    ("_io", "_assets", "progress", "parallel"),
    ("geometry",),
    ("hands", "objects"),
    ("grasp",),
    ("physics",),
    ("metrics", "sim"),
    ("data",),
    ("models",),
    ("methods",),
    ("eval",),
    ("retarget",),
    ("pretrained",),
    ("api",),
)
SURFACES = ("", "cli", "demo", "service", "service_schema", "viz")
RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units} | {unit: len(LAYERS) for unit in SURFACES}


def modules() -> dict[str, Path]:
    found = {}
    for path in (SRC / PACKAGE).rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package modules ``name`` imports (a ``from X import y`` counts X.y where that is a module)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            if target == PACKAGE or target.startswith(PACKAGE + "."):
                while target not in known:
                    target = target.rpartition(".")[0]
                found.add(target)
    return found


def unit(module: str) -> str:
    """The top-level unit of a module: ``equigrasp.sim.pool`` -> ``sim``, the package itself -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def is_cli(module: str) -> bool:
    return unit(module) == "cli"


GRAPH = {name: imports(name, path, modules()) - {name} for name, path in modules().items()}


def test_every_unit_has_a_layer():
    missing = sorted({unit(m) for m in GRAPH} - set(RANK))
    assert not missing, f"add these to LAYERS or SURFACES (and docs/architecture.md): {missing}"


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_point_down(module):
    upward = sorted(target for target in GRAPH[module]
                    if unit(target) != unit(module) and unit(module) not in SURFACES
                    and RANK[unit(target)] >= RANK[unit(module)])
    assert not upward, f"{module} imports a layer that is not below it: {upward}"


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if not is_cli(m)))
def test_only_cli_modules_import_cli_modules(module):
    cli = sorted(target for target in GRAPH[module] if is_cli(target))
    assert not cli, f"{module} imports a CLI module (call equigrasp.api instead): {cli}"


def test_data_never_imports_eval():
    offenders = sorted(m for m in GRAPH if unit(m) == "data" and any(unit(t) == "eval" for t in GRAPH[m]))
    assert not offenders, offenders


def test_the_import_graph_has_no_cycle():
    """Tarjan's strongly connected components: every one must be a single module."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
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

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_checker_sees_imports_inside_functions(tmp_path):
    known = {"equigrasp.a": tmp_path / "a.py", "equigrasp.b": tmp_path / "b.py"}
    known["equigrasp.a"].write_text("def f():\n    from equigrasp.b import g\n    return g\n")
    assert imports("equigrasp.a", known["equigrasp.a"], known) == {"equigrasp.b"}
