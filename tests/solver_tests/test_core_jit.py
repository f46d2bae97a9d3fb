"""solver.core.jit: one Python source per SPH primitive, compiled by numba for the CPU
(cached, optionally inlined) and registered, so that the CUDA target compiles the same
source with its dependencies re-bound to their device versions."""

from __future__ import annotations

import sys

import pytest

from solver.core import jit

THIS = sys.modules[__name__]


# Plain functions, registered inside the tests (into registries of their own), so that
# the package's registry holds only the package's primitives.
def _inner(x):
    return 2.0 * x


def _outer(x):
    return _inner(x) + 1.0


def _outer_on_device(x):
    return _inner(x) - 1.0


#: The Python sources (the tests rebind the module's names to their dispatchers).
INNER, OUTER = _inner, _outer


@pytest.fixture
def registry(monkeypatch):
    """Empty registries, and the module's names restored after the test."""
    monkeypatch.setattr(jit, "REGISTRY", {})
    monkeypatch.setattr(jit, "CUDA_SOURCES", {})
    for name in ("_inner", "_outer"):
        monkeypatch.setattr(THIS, name, getattr(THIS, name))
    return jit


def test_a_primitive_is_compiled_for_the_cpu_and_registered(registry):
    inner = registry.sph_function(INNER)
    THIS._inner = inner  # callers resolve the name to the CPU dispatcher
    outer = registry.sph_function(inline=True, cuda=_outer_on_device)(OUTER)
    THIS._outer = outer
    assert registry.REGISTRY == {"_inner": INNER, "_outer": OUTER}
    assert registry.CUDA_SOURCES == {"_outer": _outer_on_device}
    assert inner.py_func is INNER and outer.py_func is OUTER
    assert outer(3.0) == OUTER(3.0) == 7.0  # compiled, same answer as Python
    assert outer.targetoptions["inline"] == "always"
    assert inner.targetoptions["inline"] == "never" and inner.targetoptions["nogil"]
    assert type(inner._cache).__name__ != "NullCache"  # cache=True: compiled once, on disk


def test_device_functions_rebind_their_dependencies(registry):
    pytest.importorskip("numba.cuda")  # compiles lazily: no GPU needed to build them
    THIS._inner = registry.sph_function(INNER)
    THIS._outer = registry.sph_function(cuda=_outer_on_device)(OUTER)
    compiled = registry.cuda_device_functions()
    assert set(compiled) == {"_inner", "_outer"}
    outer, inner = compiled["_outer"], compiled["_inner"]
    # The CUDA source is the cuda= variant, and the name it calls is the device version
    # of the dependency, not the CPU dispatcher the module holds.
    assert outer.py_func.__code__ is _outer_on_device.__code__
    assert outer.py_func.__globals__["_inner"] is inner
    assert outer.py_func.__qualname__ == _outer_on_device.__qualname__
    assert inner.py_func.__code__ is INNER.__code__
    assert THIS._inner.py_func is INNER  # the module itself is left as it was


def test_the_package_registers_its_primitives():
    import solver.core.kernels  # noqa: F401 - registers the kernels

    assert jit.REGISTRY, "no primitive registered"
    for name, fn in jit.REGISTRY.items():
        assert callable(fn) and fn.__qualname__ == name
        assert not hasattr(fn, "py_func")  # the Python source, not a dispatcher
