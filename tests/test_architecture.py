"""The package's layers (docs/architecture.md): every import of ``src/swarmdrl`` points to
the same or a lower layer, and no modules import each other in a cycle."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: lowest first; a module may import its own layer and those before it
LAYERS = (
    ("swarmdrl.io", "swarmdrl.validation"),
    ("swarmdrl.envs", "swarmdrl.checkpoint"),
    ("swarmdrl.curriculum", "swarmdrl.algos", "swarmdrl.explain"),
    ("swarmdrl.experiments",),
    ("swarmdrl.thesis",),
    ("swarmdrl.cli", "swarmdrl.__init__"),
)


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int:
    for k, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    if module == "swarmdrl":
        return len(LAYERS) - 1
    raise AssertionError(f"{module}: in no layer of tests/test_architecture.py's LAYERS")


def type_checking_lines(tree: ast.Module) -> set[int]:
    """Lines of ``if TYPE_CHECKING:`` blocks: imports for annotations only."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for sub in node.body:
                lines.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return lines


def imports() -> dict[str, set[str]]:
    """Each module of the package -> the package's modules it imports at run time
    (module level or inside functions; ``from pkg import mod`` counts as ``pkg.mod``)."""
    paths = sorted((SRC / "swarmdrl").rglob("*.py"))
    known = {module_name(p) for p in paths}
    graph: dict[str, set[str]] = {}
    for path in paths:
        tree = ast.parse(path.read_text())
        skip = type_checking_lines(tree)
        targets: set[str] = set()
        for node in ast.walk(tree):
            if getattr(node, "lineno", 0) in skip:
                continue
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets.add(node.module)
                targets.update(f"{node.module}.{a.name}" for a in node.names)
        graph[module_name(path)] = {t for t in targets if t in known} - {module_name(path)}
    return graph


GRAPH = imports()


def test_the_graph_sees_the_package():
    assert len(GRAPH) > 40
    assert "swarmdrl.envs.merge.road" in GRAPH["swarmdrl.envs.merge.fast"]
    assert "swarmdrl.experiments.rundir" in GRAPH["swarmdrl.thesis.chapter4"]


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_point_down_the_layers(module):
    up = [t for t in GRAPH[module] if layer_of(t) > layer_of(module)]
    assert not up, f"{module} (layer {layer_of(module)}) imports higher layers: {up}"


def test_no_import_cycle():
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for t in sorted(GRAPH.get(m, ())):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(t) :] + [t]))
            elif t not in state:
                visit(t)
        path.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_experiments_know_no_thesis():
    for module, targets in GRAPH.items():
        if module.startswith("swarmdrl.experiments"):
            assert not [t for t in targets if t.startswith("swarmdrl.thesis")], module


#: modules allowed past :data:`MAX_LINES`: one simulation kernel each
KERNELS = {"swarmdrl.envs.merge.fast"}  # the merge road as arrays, compiled by numba
MAX_LINES = 600


def test_modules_stay_small():
    long = {
        module_name(p): n
        for p in (SRC / "swarmdrl").rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert set(long) <= KERNELS, f"modules over {MAX_LINES} lines: {long}"
