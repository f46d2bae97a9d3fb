"""numba's cache keyed by the packages' whole source (solver.core.numba_cache): an edit to an
inlined file compiles afresh instead of running the old machine code."""

import importlib.util
import os
import sys

from solver.core import kernels, numba_cache
from solver.core.numba_cache import package_of, package_stamp, source_stamp


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_the_stamp_follows_every_file_of_the_package_and_not_its_times(tmp_path):
    write(tmp_path / "pkg/a.py", "x = 1\n")
    write(tmp_path / "pkg/sub/b.py", "y = 2\n")
    write(tmp_path / "other/c.py", "z = 3\n")
    first = source_stamp(tmp_path, ("pkg",))
    os.utime(tmp_path / "pkg/a.py", (1, 1))                       # a checkout's new times
    assert source_stamp(tmp_path, ("pkg",)) == first
    write(tmp_path / "other/c.py", "z = 4\n")                     # outside the folders
    assert source_stamp(tmp_path, ("pkg",)) == first
    write(tmp_path / "pkg/sub/b.py", "y = 3\n")                   # an inlined file edited
    assert source_stamp(tmp_path, ("pkg",)) != first
    write(tmp_path / "pkg/sub/b.py", "y = 2\n")
    write(tmp_path / "pkg/sub/new.py", "")                        # a file added
    assert source_stamp(tmp_path, ("pkg",)) != first


def test_which_functions_are_stamped_by_which_package():
    assert package_of("solver") == package_of("solver.backends.cpu") == "solver"
    assert package_of("solver_sweep_paper_gather_0123abcd") == "solver"  # generated sweeps
    assert package_of("flowstruct.gradients.vgt_loops") == "flowstruct"
    assert package_of("solverx") is None and package_of("numpy") is None
    assert package_of("__main__") is None


def test_a_solver_function_is_cached_under_its_package_stamp():
    cached = next(f for f in vars(kernels).values() if getattr(f, "_cache", None) is not None
                  and hasattr(f._cache, "_cache_path"))
    folder = os.path.basename(cached._cache._cache_path)
    assert folder == "src-" + package_stamp("solver")
    assert len(package_stamp("solver")) == 16 and package_stamp("solver") != package_stamp(
        "flowstruct")  # flowstruct's stamp also covers its own files


def test_functions_of_other_modules_keep_numbas_own_cache(tmp_path):
    write(tmp_path / "user_module.py", "import numba\n\n@numba.njit(cache=True)\n"
                                       "def twice(x):\n    return 2 * x\n")
    spec = importlib.util.spec_from_file_location("user_module", tmp_path / "user_module.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["user_module"] = module
    try:
        spec.loader.exec_module(module)
        locator = module.twice._cache._impl.locator
        assert not isinstance(locator, numba_cache._SourceStamped)
        assert module.twice(21) == 42
    finally:
        del sys.modules["user_module"]


def test_install_registers_the_locators_once():
    from numba.core import caching

    numba_cache.install()
    numba_cache.install()
    stamped = [c for c in caching.CacheImpl._locator_classes
               if issubclass(c, numba_cache._SourceStamped)]
    assert stamped == list(numba_cache.LOCATORS)
