"""The memory a run needs, from its scene alone: an upper bound of its peak resident memory.

The estimate (:func:`memory_bytes`) is the sum of

* :data:`BASELINE_BYTES`: the process before its particles (the interpreter, numpy, numba
  and llvmlite with the JIT compiler at work on a cold cache, netCDF4 and HDF5);
* :data:`MEMORY_MARGIN` x the arrays the run allocates, each counted as if all were alive
  at once, array by array from the stepper (:class:`solver.integrator.Stepper` and its backend, :mod:`solver.backends.ops`), the neighbour and
  cell lists (:mod:`solver.core.neighbours`), the force pass's blocks
  (:func:`solver.backends.cpu.pair_blocks`) and the output's frame: particles x
  :func:`bytes_per_particle` + fluid x :func:`bytes_per_fluid_particle` + cells x
  :data:`BYTES_PER_CELL`;
* :data:`MEMORY_MARGIN` x :func:`history_cache_bytes`: the netCDF chunk cache of the
  history's per-frame variables, which keeps the chunks written until it is full.

The constants are measured by ``benchmarks/preflight_memory.py`` (the peak resident memory
of runs over a ladder of sizes, both dimensions, every scheme, both precisions, with and
without tracers and an inlet); docs/performance.md, *Memory estimate*, states the ratio of
the estimate to the measured peak at every rung (at least 1) and how the constants follow
from it. :mod:`solver.preflight` refuses a run whose estimate exceeds the memory available.
"""

from __future__ import annotations

import math

from .backends.cpu import PAIR_BLOCKS
from .core.history import CHUNK_PARTICLES
from .core.kernels import SUPPORT
from .core.neighbours import REACH, VERLET_SKIN

#: The process before its particles, numba compiling every pass (an empty cache): the
#: largest zero-particle intercept of the cold runs measured, 391 MB (the corrected scheme
#: with shifting), times the margin, rounded up (docs/performance.md, *Memory estimate*).
BASELINE_BYTES = 450 * 2**20
#: Safety margin over the count of the arrays. The count alone is above the measured
#: memory per particle in every case measured (0.71-0.95 of it over the ladder, 0.97 for
#: a 3D fluid particle: not every transient counted is alive at the peak, and the list
#: rows of walls that stay dry are never touched); the margin covers what was not measured.
MEMORY_MARGIN = 1.15
#: Memory of one cell of the cell list: its start offset (int64) twice (a list build makes
#: the new one while the stepper holds the last), the counting sort's fill pointer (int64)
#: and the fluid prefix sum (int32). Measured: 23.8 bytes per cell (the 3D dam break's
#: domain enlarged, docs/performance.md).
BYTES_PER_CELL = 28
#: The history's chunk cache per variable when netCDF4 cannot say (netCDF-C's default).
DEFAULT_CHUNK_CACHE = 64 * 2**20


def item_size(scene) -> int:
    """Bytes of one float of the run's state (``numerics.precision``)."""
    return 4 if scene.numerics.precision == "float32" else 8


def list_capacity(scene) -> int:
    """The neighbour list's starting columns per row, as the stepper sets them: 1.5 x the
    scene's neighbours within the list radius (kernel support plus skin), plus 8."""
    grow = ((SUPPORT + VERLET_SKIN) / SUPPORT) ** scene.dimension
    return int(1.5 * scene.neighbours * grow) + 8


def bytes_per_particle(scene) -> int:
    """Memory per particle of any kind (fluid, wall, inlet, tracer), array by array.

    The stepper's state (ids, kind; position, velocity, acceleration, XSPH velocity, the
    predictor-corrector's four copies and the list's origin; mass, density, pressure,
    ``p / rho^2``, sound speed), the new copies of the state a cell sort makes and the cell
    sorts' ``cell`` and ``order``, the geometry's particles (float64, alive through the
    first evaluation) and the table's parents, the neighbour list (its int32 rows, with a
    scratch column, and counts; the searched rows, the row indices and the force pass's
    rank), a frame in id order and scattered (float64 at most), and the scheme's arrays
    (:func:`_scheme_values`).
    """
    dim, item = scene.dimension, item_size(scene)
    state = 9 + item * (9 * dim + 5)
    resort = 9 + item * (2 * dim + 5) + 32
    built = 25 + 16 * dim
    listed = 4 * (list_capacity(scene) + 1) + 4 + 8 + 16 + 8
    frame = 2 * 8 * (2 * dim + 2)
    return state + resort + built + listed + frame + item * _scheme_values(scene)


def _scheme_values(scene) -> int:
    """Floats per particle of the scheme: the carried density's rate and last value
    (delta, corrected), the corrected scheme's matrix ``L_a`` and support flag, and the
    gradients of particle shifting (``numerics.shifting`` > 0)."""
    nm, dim = scene.numerics, scene.dimension
    values = 2 if nm.scheme in ("delta", "corrected") else 0
    if nm.scheme == "corrected":
        values += 10 + (15 if nm.shifting > 0 else 0)
    elif nm.shifting > 0:
        values += dim
    return values


def bytes_per_fluid_particle(scene) -> int:
    """Memory per fluid particle besides :func:`bytes_per_particle`: the energy budget's
    float64 copies of mass, position, velocity and density, and the force pass's
    :data:`~solver.backends.cpu.PAIR_BLOCKS` layers of acceleration and XSPH with the
    summation density's (paper) or the density rate's (delta). The corrected scheme
    allocates those layers but never writes them, and memory never written is not
    resident (the layers are ``np.zeros``: pages mapped on first touch)."""
    dim, item = scene.dimension, item_size(scene)
    per_layer = 0 if scene.numerics.scheme == "corrected" else 2 * dim + 1
    return PAIR_BLOCKS * per_layer * item + 8 * (2 * dim + 2)


def cell_count(scene) -> float:
    """The cells of the neighbour search's grid (an upper bound: float, may be inf): cells
    of edge (support + skin) / REACH over the domain (:func:`solver.core.neighbours.make_grid`)."""
    edge = (SUPPORT + VERLET_SKIN) * scene.smoothing_length / REACH
    dom = scene.domain
    return math.prod((hi - lo) / edge + 1.0 for lo, hi in zip(dom.lower, dom.upper))


def history_cache_bytes(scene, particles: float, frames: float) -> float:
    """The chunk cache of the history's per-frame variables (position and velocity
    components, density, pressure): netCDF keeps each chunk written in the cache of its
    variable until that is full, at netCDF4's default size (64 MiB). A frame's last chunk
    of :data:`~solver.core.history.CHUNK_PARTICLES` particles is a whole chunk, however
    few particles it holds. (The cache's 1000 slots held it to about 40 MB a variable in
    the 3D dam break, docs/performance.md; the bound does not count on them.)"""
    item = 4 if "float32" in (scene.numerics.precision, scene.output.precision) else 8
    written = frames * (particles + CHUNK_PARTICLES) * item  # whole chunks, rounded up
    return (2 * scene.dimension + 2) * min(written, _chunk_cache())


def _chunk_cache() -> float:
    """netCDF4's default chunk cache of a variable [bytes]."""
    try:
        import netCDF4

        return float(netCDF4.get_chunk_cache()[0])
    except Exception:  # noqa: BLE001 - no netCDF4 to ask: netCDF-C's default
        return float(DEFAULT_CHUNK_CACHE)


def memory_bytes(scene, counts) -> float:
    """The estimate (module docstring) for ``counts`` = (particles, fluid, cells, frames)."""
    particles, fluid, cells, frames = counts
    arrays = (particles * bytes_per_particle(scene) + fluid * bytes_per_fluid_particle(scene)
              + cells * BYTES_PER_CELL)
    cache = history_cache_bytes(scene, particles, frames)
    return BASELINE_BYTES + MEMORY_MARGIN * (arrays + cache)
