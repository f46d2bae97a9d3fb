"""The package boundaries of the README's Layout section, checked on the source.

- ``solver.core`` (kernels, neighbours, pair physics, the history schema and writer, the
  compilation targets) imports nothing else of ``solver``;
- ``flowstruct`` imports only ``solver.core`` and ``solver``'s public API (``import
  solver`` / ``from solver import ...``);
- ``solver`` never imports ``flowstruct``;
- no import cycle among the two packages' modules, counting the imports inside functions too
  (a cycle broken only by a deferred import is still two modules that need each other);
- the backends (``solver.backends``) import only the core and each other: nothing runs back
  up into the stepper, the runner or the scene;
- nothing is compiled with ``fastmath`` (a compiled primitive's bits must not depend on its
  first caller);
- tests mirror the modules: every module has a test file of its name, and no two test files
  share one.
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


PUBLIC_SOLVER = {"load_scene", "list_scenes", "run", "main", "exit_process", "Scene",
                 "SceneError", "SimulationError", "RunSummary", "scene_from_toml",
                 "parse_override"}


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


# -- layers and cycles ------------------------------------------------------------------------


def module_name(path):
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules():
    """Every module of both packages, by dotted name."""
    return {module_name(p): p for package in ("solver", "flowstruct") for p in sources(package)}


def imported_targets(path, modules):
    """The modules of ``modules`` that ``path`` imports anywhere in its source.

    ``from pkg import name`` counts as an import of ``pkg.name`` where that is a module, and of
    ``pkg`` (its ``__init__``) otherwise, as Python resolves it.
    """
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            candidates = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                          for a in node.names]
        else:
            continue
        for candidate in candidates:
            while candidate and candidate not in modules:
                candidate = candidate.rpartition(".")[0]
            if candidate and candidate != name:
                targets.add(candidate)
    return targets


def import_cycles(graph):
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles():
    modules = package_modules()
    graph = {name: imported_targets(path, modules) for name, path in modules.items()}
    cycles = import_cycles(graph)
    assert not cycles, "modules that import each other (directly or round a loop): " + \
        "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_check_finds_a_cycle():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("path", sources("solver/backends"), ids=lambda p: p.name)
def test_backends_import_only_the_core_and_each_other(path):
    modules = package_modules()
    bad = [m for m in imported_targets(path, modules)
           if m.split(".")[0] == "solver"
           and not m.startswith(("solver.core", "solver.backends"))]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}, a layer above the backends"


# -- each loop written once --------------------------------------------------------------------

INTEGRATION_SHELLS = ("advance", "advance_density", "extrapolate", "add_gravity",
                      "apply_shifting", "step_limits", "wrap_and_check", "max_displacement")


def functions(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    return {node.name: node for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}


@pytest.mark.parametrize("backend", ["cpu.py", "cuda_kernels.py"])
def test_integration_loops_are_shells(backend):
    """The integration loops of both backends call their per-particle body in
    solver.backends.integration_bodies and decide nothing by particle kind themselves."""
    bodies = set(functions(ROOT / "solver/backends/integration_bodies.py"))
    shells = functions(ROOT / "solver/backends" / backend)
    for name in INTEGRATION_SHELLS:
        node = shells[name]
        called = {c.func.id for c in ast.walk(node)
                  if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
        assert called & bodies, f"{backend}: {name} calls no body of integration_bodies"
        kinds = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)
                 and n.id.startswith("KIND_")}
        assert not kinds, f"{backend}: {name} tests particle kinds itself ({kinds})"


# -- function size (README: at most ~60 lines of code, ~8 positional arguments) ------------------

#: Functions over the limits, not yet shortened (their files are in other work at present).
SIZE_EXCEPTIONS = {
    # nine scalars, the symbols of Monaghan's term (m_b, v.x, r^2, h, c_a, c_b, 1/rho_ab,
    # alpha, beta); a record would have to be built per pair
    ("solver/core/physics.py", "artificial_viscosity_pair"),
}


def code_lines(path_lines, node):
    """Lines of ``node``'s body that are neither blank, comments nor its docstring."""
    body = node.body
    start = body[0].lineno
    first = body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
            and isinstance(first.value.value, str):
        start = first.end_lineno + 1
    return sum(1 for line in path_lines[start - 1:node.end_lineno]
               if line.strip() and not line.strip().startswith("#"))


def oversized(path):
    lines = path.read_text().splitlines()
    for node in ast.walk(ast.parse("\n".join(lines), filename=str(path))):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        args = node.args.posonlyargs + node.args.args
        positional = len(args) - (1 if args and args[0].arg in ("self", "cls") else 0)
        if code_lines(lines, node) > 60 or positional > 8:
            yield node.name


@pytest.mark.parametrize("path", sources("solver") + sources("flowstruct"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_functions_are_short(path):
    rel = str(path.relative_to(ROOT))
    big = [name for name in oversized(path) if (rel, name) not in SIZE_EXCEPTIONS]
    assert not big, f"{rel}: over 60 lines of code or 8 positional arguments: {big}"


# -- tests mirror the modules, each file under its own name ------------------------------------


def test_no_two_test_files_share_a_name():
    """pytest imports test files by their base name (tests/ has no packages): two files of one
    name shadow each other, and a helper imported from one (``from test_history import ...``)
    comes from the other when both run in one process."""
    seen = {}
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        seen.setdefault(path.name, []).append(str(path.relative_to(ROOT)))
    clashes = {name: paths for name, paths in seen.items() if len(paths) > 1}
    assert not clashes, f"test files sharing a name: {clashes}"


# -- compiled code does not depend on which function numba compiled first ---------------------


def fastmath_uses(path):
    """Line numbers of every ``fastmath`` keyword in a source file's calls."""
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Call):
            for keyword in node.keywords:
                if keyword.arg == "fastmath":
                    yield keyword.value.lineno


@pytest.mark.parametrize("path", sources("solver") + sources("flowstruct"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_nothing_is_compiled_with_fastmath(path):
    """numba compiles a shared callee (a kernel, a pair formula) once per signature, with the
    flags of the first caller that needs it (numba issue 7168), and caches that machine code.
    One ``fastmath`` caller, even with ``contract`` alone, then decides the bits of every
    other caller of the same primitive, by the order in which a process first compiled them:
    the CPU gather disagreed with the CUDA simulator at 1e-15 after a run of the default
    backend had filled the cache (solver/backends/cpu.py's docstring)."""
    lines = list(fastmath_uses(path))
    assert not lines, f"{path.relative_to(ROOT)}: fastmath at lines {lines}"


def test_the_fastmath_check_finds_one(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text("import numba\n\n\n@numba.njit(fastmath={'contract'})\ndef f(x):\n"
                       "    return x\n")
    assert list(fastmath_uses(planted)) == [4]


def mirror_names(module):
    """The test file names that mirror ``module``: ``test_<stem>.py`` or, where two modules
    share a stem, ``test_<parent>_<stem>.py`` (a leading underscore dropped)."""
    stem = module.stem.lstrip("_")
    return {f"test_{stem}.py", f"test_{module.parent.name}_{stem}.py"}


def test_every_module_has_a_test_file_of_its_name():
    """Tests mirror the modules: each module of both packages (``__main__`` aside, a
    two-line entry point the CLI tests run) has a test file named after it, so a reader
    finds a module's tests, and a new module without tests shows here."""
    tests = {path.name for path in (ROOT / "tests").rglob("test_*.py")}
    missing = [str(path.relative_to(ROOT)) for path in sources("solver") + sources("flowstruct")
               if path.name not in ("__init__.py", "__main__.py")
               and not mirror_names(path) & tests]
    assert not missing, f"modules without a test file of their name: {missing}"


def test_mirror_names():
    assert mirror_names(Path("flowstruct/io/readers/_common.py")) == {
        "test_common.py", "test_readers_common.py"}
    assert mirror_names(Path("solver/backends/cuda_kernels.py")) == {
        "test_cuda_kernels.py", "test_backends_cuda_kernels.py"}
