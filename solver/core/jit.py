"""How SPH primitives are compiled: one Python source, several numba targets.

Kernels, EOS and pair formulas are written as plain Python functions of scalars and
decorated with :func:`sph_function`. The decorator compiles them with ``numba.njit`` for the
CPU loops (cached on disk, so a second run does not compile again) and records the original
Python function, so that the CUDA backend can compile the very same source with
``numba.cuda.jit(device=True)``: CPU and GPU physics cannot drift apart.
"""

from __future__ import annotations

import numba

#: name -> original Python function of every SPH primitive, for other targets.
REGISTRY: dict[str, object] = {}

#: name -> the CUDA source of a primitive whose CUDA version differs from its CPU one (a
#: target-specific accessor such as :func:`solver.core.neighbours.neighbour`).
CUDA_SOURCES: dict[str, object] = {}


def sph_function(fn=None, *, inline=False, cuda=None):
    """Compile a scalar SPH primitive for the CPU and register its Python source.

    ``@sph_function(inline=True)`` has numba inline the function into its CPU callers (at
    the numba IR level): for small helpers called once per row of cells or per pair,
    whose call overhead is measured to matter (the neighbour search's row bounds: 0.73 ->
    0.66 s for 1M particles), and for the per-particle bodies of the pair loops. The CUDA
    compiler inlines device functions anyway.

    ``cuda``: another Python function, with the same signature, that
    :func:`cuda_device_functions` compiles under this name instead of ``fn``: a primitive
    that must differ between the targets (the neighbour list's axis order). Callers are
    written once against the name.
    """
    if fn is None:
        return lambda f: sph_function(f, inline=inline, cuda=cuda)
    REGISTRY[fn.__qualname__] = fn
    if cuda is not None:
        CUDA_SOURCES[fn.__qualname__] = cuda
    return numba.njit(cache=True, nogil=True, inline="always" if inline else "never")(fn)


def cuda_device_functions() -> dict:
    """Every registered primitive compiled with ``numba.cuda.jit(device=True)``.

    Returns ``{name: device function}``. Each function is the registered Python source
    itself (or its ``cuda=`` variant, see :func:`sph_function`), re-bound so that the
    other primitives it calls (``kernel_shape`` calls ``wendland_c2``, ...) resolve to
    their CUDA versions rather than to the CPU dispatchers its module holds. Device functions compile lazily, at the first launch of
    a kernel that calls them. The dictionary holds the primitives of every module imported
    so far: a caller imports the modules whose primitives it uses first.
    """
    import types

    from numba import cuda

    compiled: dict = {}

    def build(name):
        if name not in compiled:
            fn = CUDA_SOURCES.get(name, REGISTRY[name])
            scope = dict(fn.__globals__)
            for dep in fn.__code__.co_names:
                target = scope.get(dep)
                if dep != name and dep in REGISTRY and \
                        getattr(target, "py_func", None) is REGISTRY[dep]:
                    scope[dep] = build(dep)
            clone = types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__,
                                       fn.__closure__)
            clone.__qualname__ = fn.__qualname__
            clone.__doc__ = fn.__doc__
            compiled[name] = cuda.jit(device=True)(clone)
        return compiled[name]

    for name in list(REGISTRY):
        build(name)
    return compiled
