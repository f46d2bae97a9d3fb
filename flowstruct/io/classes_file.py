"""The classes file of ``flowstruct analyse``, written one frame at a time.

``<stem>_classes.nc`` holds the invariants ``P``, ``Q``[, ``R``], ``Delta`` (eqs. 17-20 of
"Flow Structure Detection with Smoothed Particle Hydrodynamics"; docs/method.md §3) and
the class (Fig. 9) of every listed particle in every frame, in the history's own layout
and codec (``data_schema.md``, "Classes and PDF files"):

* only the particles that can have a class are listed: the fluid (kind 0). Walls and
  tracers have no velocity gradient (their class is undefined in every frame), so they are
  left out; the ``particle`` coordinate holds the ids of the listed particles and the
  global attribute ``particles`` says which they are;
* chunked by frame (:data:`solver.core.history.CHUNK_FRAMES` x
  :data:`~solver.core.history.CHUNK_PARTICLES`), zlib (level
  :data:`~solver.core.history.COMPLEVEL`) with byte shuffle and fletcher32 checksums, as
  the history's per-frame variables;
* the invariants as float32 and the class as int8. The invariants are those of the
  normalised (eq. 29) tensor, dimensionless and bounded (``|Q| <= 1``, ``|R| <= 0.2``),
  whose accuracy is the SPH estimate's (eq. 27, docs/method.md §2), far coarser than
  float32's relative 6e-8; the class is computed in float64 before it is stored, so it can differ
  from a class recomputed from the stored float32 values only where ``|Delta|`` is below
  1e-8 (:mod:`flowstruct.eulerian.classify`);
* ``time`` in seconds (``units = "s"``, a duration as in the history: data_schema.md,
  "Time"), one value per frame.
"""

from __future__ import annotations

import numpy as np

from solver.core import schema
from solver.core.history import CHUNK_FRAMES, CHUNK_PARTICLES, COMPLEVEL
from solver.core.netcdf_lock import NETCDF_LOCK

#: What the ``particles`` attribute says about the listed particles.
PARTICLES_TEXT = ("fluid particles only (kind 0): walls and tracers have no velocity "
                  "gradient, so their class is undefined (-1) in every frame and they are "
                  "not listed; 'particle' holds the ids of the listed particles")


def listed_particles(kind):
    """Indices (into the history's ``particle`` axis) of the particles the file lists."""
    return np.flatnonzero(np.asarray(kind) == schema.KIND_FLUID)


class ClassesFile:
    """Write a classes file frame by frame (module docstring for its layout).

    Parameters
    ----------
    path : path
        The file to create (a temporary path: the caller renames it into place).
    ids : array_like of int
        Ids of the listed particles (:func:`listed_particles` of the history's ``kind``).
    names : sequence of str
        The invariants to store (``P``, ``Q``[, ``R``], ``Delta``).
    dtype : numpy dtype
        Their stored precision.
    attrs : dict
        Global attributes (provenance, the chain's settings).
    """

    def __init__(self, path, ids, names, dtype, attrs):
        import netCDF4

        self.names, self.frames = tuple(names), 0
        n = max(1, len(ids))
        with NETCDF_LOCK:
            self._nc = nc = netCDF4.Dataset(path, "w", format="NETCDF4")
            nc.setncatts({**attrs, "particles": PARTICLES_TEXT})
            nc.createDimension("time", None)
            nc.createDimension("particle", len(ids))
            time = nc.createVariable("time", "f8", ("time",))
            time.setncatts({"units": schema.TIME_UNITS, "long_name": "simulated time"})
            particle = nc.createVariable("particle", "i8", ("particle",))
            particle.setncatts({"long_name": "particle id (the history's trajectory id)",
                                "cf_role": "trajectory_id"})
            particle[:] = np.asarray(ids, dtype=np.int64)
            self._chunks = (CHUNK_FRAMES, min(CHUNK_PARTICLES, n))
            self._dtype = np.dtype(dtype)

    def create(self, name, attrs, dtype=None):
        """A per-frame variable ``name(time, particle)`` with ``attrs``."""
        dtype = self._dtype if dtype is None else np.dtype(dtype)
        fill = {"fill_value": dtype.type(np.nan)} if dtype.kind == "f" else {}
        with NETCDF_LOCK:
            var = self._nc.createVariable(
                name, dtype, ("time", "particle"), compression="zlib", complevel=COMPLEVEL,
                shuffle=True, fletcher32=True, chunksizes=self._chunks, **fill)
            var.setncatts({k: _attr(v) for k, v in attrs.items()})

    def append(self, time, values):
        """One frame: ``time`` [s] and ``values`` {name: array over the listed particles}."""
        k = self.frames
        with NETCDF_LOCK:
            self._nc["time"][k] = float(time)
            for name, array in values.items():
                var = self._nc[name]
                var[k, :] = np.asarray(array, dtype=var.dtype)
        self.frames += 1

    def close(self):
        with NETCDF_LOCK:
            if self._nc.isopen():
                self._nc.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _attr(value):
    """An attribute netCDF4 stores: numpy arrays keep their type (a flag variable's
    ``flag_values`` must have the variable's type)."""
    return np.asarray(value) if isinstance(value, (list, tuple)) else value
