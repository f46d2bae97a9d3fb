"""The shared layer of the solver: kernels, neighbours, pair terms, operators, the history
schema and writer, the compilation targets (``docs/developer.md``).

Importing it first keys numba's on-disk cache by the packages' whole source
(:mod:`solver.core.numba_cache`), before any module of ``solver`` or ``flowstruct`` compiles.
"""

from . import numba_cache as _numba_cache

_numba_cache.install()
