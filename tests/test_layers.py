"""The house rules of docs/architecture.md, checked on the source: layers, cycles, sizes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: docs/architecture.md's layers, lowest first: a module imports only its own layer or lower ones.
LAYERS = (
    ("solver",),
    ("tracker.errors", "tracker.video", "tracker.provenance", "tracker.artefacts"),
    ("tracker.lights", "tracker.blobs", "tracker.tracking", "tracker.identify", "tracker.lens"),
    ("tracker.formats", "tracker.corrections", "tracker.render"),
    ("tracker.trial",),
    ("tracker.scan", "tracker.camera", "tracker.parallel"),
    ("tracker.stages",),
    ("tracker.report",),
    ("tracker.pipeline", "tracker.review", "tracker.batch"),
    ("tracker.cli",),
)
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    found = {}
    for package in ("solver", "tracker"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _layer(module: str) -> int | None:
    for index, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return index
    return None


def _imports(module: str, path: Path) -> set[str]:
    """The solver/tracker modules ``module`` imports, at its top or inside functions."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    named = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            named.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            named.update(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base
                         for alias in node.names)
    targets = set()
    for name in named:
        while name not in MODULES and "." in name:
            name = name.rpartition(".")[0]
        # A package's __init__ naming its own submodules is its API, not a dependency.
        if name in MODULES and name != module and not (path.name == "__init__.py" and name.startswith(module + ".")):
            targets.add(name)
    return targets


GRAPH = {module: _imports(module, path) for module, path in MODULES.items()}


def test_every_module_has_a_layer():
    assert [m for m in MODULES if m != "tracker" and _layer(m) is None] == []


def test_no_module_imports_a_higher_layer():
    upward = [f"{a} -> {b}" for a, targets in GRAPH.items() for b in targets
              if _layer(a) is not None and _layer(b) is not None and _layer(b) > _layer(a)]
    assert upward == []


def test_solver_never_imports_tracker():
    assert [a for a, targets in GRAPH.items() if a.startswith("solver")
            and any(t.startswith("tracker") for t in targets)] == []


def test_no_import_cycles():
    """Depth-first search for a back edge, imports inside functions counted."""
    state: dict[str, int] = {}  # 1 on the path, 2 done
    cycles = []

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                cycles.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert cycles == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_and_function_sizes(module):
    path = MODULES[module]
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_MODULE_LINES
    long = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            has_docstring = (isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                             and isinstance(body[0].value.value, str))
            start = (body[1].lineno if len(body) > 1 else node.end_lineno) if has_docstring else body[0].lineno
            if node.end_lineno - start + 1 > MAX_FUNCTION_LINES:
                long.append(node.name)
    assert long == []


def test_no_module_exports_names_lazily():
    """No module-level ``__getattr__``: every public name is visible to static tools (docs/decisions.md)."""
    lazy = [name for name, path in MODULES.items()
            if any(isinstance(node, ast.FunctionDef) and node.name == "__getattr__"
                   or isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__getattr__" for t in node.targets)
                   for node in ast.parse(path.read_text()).body)]
    assert lazy == []
