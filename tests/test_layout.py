"""The package's layout: imports run only downwards between its sub-packages, with no cycle.

Every ``import`` of an orthofric module (at the top of a file or inside a function) is read
from the source, so a lazy import cannot hide an upward dependency."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "orthofric"

LAYERS = ("_mpi", "_blas", "profiling", "io", "qp", "fem", "feti", "friction", "model", "post",
          "run", "cli", "benchmarks")
"""orthofric's parts from the bottom up: each may import only the parts before it (and
itself). The QP layer knows no finite elements; nothing but the benchmarks knows them."""


def _modules() -> dict[str, Path]:
    return {".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(
        ".__init__"): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, module: str) -> set[str]:
    """The orthofric modules a file imports (absolute or relative, anywhere in it)."""
    found = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m == "orthofric" or m.startswith("orthofric.")}


def _part(module: str) -> str:
    """The layer of a module: its sub-package or top-level module ('' for the package)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


MODULES = _modules()
GRAPH = {m: {i for i in _imports(p, m) if i in MODULES and i != m} for m, p in MODULES.items()}


def test_every_part_is_a_known_layer():
    assert {_part(m) for m in MODULES} - {""} == set(LAYERS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_downwards(module):
    me = _part(module)
    if not me:
        return
    upward = sorted(i for i in GRAPH[module] if _part(i) and _part(i) != me
                    and LAYERS.index(_part(i)) > LAYERS.index(me))
    assert not upward, f"{module} imports from a higher layer: {upward}"


def test_no_import_cycle():
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_at_most_eight_modules_at_the_top():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 8, top
