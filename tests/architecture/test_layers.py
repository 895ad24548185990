"""The packages import each other in one direction only: the solver's folders are layers, each importing only from
the layers below it; the solver imports no web or queue code, and the API no geometry.

Read from the source (ast), every import counted, the ones inside functions too: a deferred import hides a
cycle from Python, not from the next engineer.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("solver", "jobstore", "service", "worker", "cli")
# bottom first; a layer may import from itself and from any layer before it
SOLVER_LAYERS = (
    ("solver.errors", "solver.options", "solver.limits", "solver.rows", "solver.bvh", "solver.sparse_solve",
     "solver.mesh", "solver.units", "solver.part_sums"),
    ("solver.segmentation",),
    ("solver.io",),
    ("solver.terms",),
    ("solver.solve", "solver.registration", "solver.evaluation"),
    ("solver.sequence",),
    ("solver.rig",),
    ("solver",),  # the package itself: its public names
)
# what the API may take from the solver: errors, limits and option schemas, no geometry
SERVICE_MAY_IMPORT = ("solver.errors", "solver.limits", "solver.options")


def project_modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path
    return modules


def imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``path`` imports, wherever the import stands."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found.update(n for n in names if n in modules)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports(path, modules) - {name} for name, path in modules.items()}


def layer_of(module: str) -> int:
    best = None
    for k, layer in enumerate(SOLVER_LAYERS):
        for prefix in layer:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > best[1]):
                best = (k, len(prefix))
    assert best is not None, f"{module} is in no layer of SOLVER_LAYERS"
    return best[0]


def test_no_import_cycle(graph):
    """Depth-first search for a back edge over every module."""
    state, stack = {}, []

    def visit(module):
        state[module] = "open"
        stack.append(module)
        for other in sorted(graph[module]):
            if state.get(other) == "open":
                cycle = stack[stack.index(other):] + [other]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if other not in state:
                visit(other)
        stack.pop()
        state[module] = "done"
    for module in sorted(graph):
        if module not in state:
            visit(module)


def test_solver_layers_import_downwards(graph):
    upward = [f"{a} ({layer_of(a)}) imports {b} ({layer_of(b)})" for a, bs in graph.items() if a.startswith("solver")
              for b in bs if b.startswith("solver") and layer_of(b) > layer_of(a)]
    assert not upward, "\n".join(sorted(upward))


def test_solver_has_no_web_or_queue_code(graph):
    outside = [f"{a} imports {b}" for a, bs in graph.items() if a.startswith("solver")
               for b in bs if not b.startswith("solver")]
    assert not outside, "\n".join(outside)


def test_service_runs_no_geometry(graph):
    """The API reads, validates and stores through jobstore; of the solver it takes errors, limits and options."""
    geometry = [f"{a} imports {b}" for a, bs in graph.items() if a.startswith("service")
                for b in bs if b.startswith("solver") and not b.startswith(SERVICE_MAY_IMPORT)]
    assert not geometry, "\n".join(geometry)
