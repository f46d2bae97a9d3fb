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


def sph_function(fn):
    """Compile a scalar SPH primitive for the CPU and register its Python source."""
    REGISTRY[fn.__qualname__] = fn
    return numba.njit(cache=True, nogil=True)(fn)
