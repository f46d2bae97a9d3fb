"""The package boundaries of the README's Layout section, checked on the source.

- ``solver.core`` (kernels, neighbours, pair physics, the history schema and writer, the
  compilation targets) imports nothing else of ``solver``;
- ``flowstruct`` imports only ``solver.core`` and ``solver``'s public API (``import
  solver`` / ``from solver import ...``);
- ``solver`` never imports ``flowstruct``.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path):
    """Absolute names of every module imported by a source file (relative ones resolved)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            names += [f"{base}.{alias.name}" if base in ("solver", "solver.core") else base
                      for alias in node.names]
    return names


def sources(package):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", sources("solver/core"), ids=lambda p: p.name)
def test_core_imports_nothing_else_of_solver(path):
    bad = [m for m in imported_modules(path)
           if m.split(".")[0] == "solver" and not m.startswith("solver.core")]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


PUBLIC_SOLVER = {"load_scene", "list_scenes", "run", "main", "Scene", "SceneError",
                 "SimulationError", "RunSummary", "scene_from_toml", "parse_override"}


@pytest.mark.parametrize("path", sources("flowstruct"), ids=lambda p: p.name)
def test_flowstruct_uses_only_the_core_and_the_public_api(path):
    bad = []
    for m in imported_modules(path):
        if m.split(".")[0] != "solver" or m == "solver" or m.startswith("solver.core"):
            continue
        if m.count(".") == 1 and m.split(".")[1] in PUBLIC_SOLVER:
            continue
        bad.append(m)
    assert not bad, f"{path.relative_to(ROOT)} imports solver internals {bad}"


@pytest.mark.parametrize("path", sources("solver"), ids=lambda p: p.name)
def test_solver_never_imports_flowstruct(path):
    bad = [m for m in imported_modules(path) if m.split(".")[0] == "flowstruct"]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
