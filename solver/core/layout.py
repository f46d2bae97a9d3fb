"""Read one frame of a particle history, in either on-disk layout, with netCDF4.

Two layouts exist (data_schema.md, *Layouts*):

- **current**: ``time(obs)``, one value per frame; the particles of the kinds listed in
  the ``static_kinds`` global attribute (the fixed walls) have position and velocity in
  frame 0 only, the fill value in later frames;
- **legacy** (files written before the static rule): ``time(obs, trajectory)``, NaN
  where a particle does not exist, and every value in every frame.

:func:`frame_times` and :func:`read_frame` give both as the legacy layout's full arrays,
so the solver's own readers (``--resume``, the tracer copy) need not know which is which.
The lazy xarray reader is :mod:`flowstruct.io.history_layout`.

A frame is complete when its time is written: the writer puts a frame's fields on disk
first and its time after (:meth:`solver.core.history.HistoryWriter.write_frame`), so a
writer killed inside a frame leaves a last frame with fields but no time, which
:func:`complete_frames` does not count.
"""

from dataclasses import dataclass

import numpy as np

from . import schema


@dataclass(frozen=True)
class Frame:
    """One frame, every particle: NaN where a particle does not exist."""

    time: float
    exists: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    #: The frame's energy budget by name (``schema.ENERGY_VARIABLES``); None for a file
    #: without it.
    energy: dict | None = None


def has_energy(nc) -> bool:
    """Whether ``nc`` has the energy budget (every one of ``schema.ENERGY_VARIABLES``)."""
    return all(name in nc.variables for name in schema.ENERGY_VARIABLES)


def read_energy(nc, k) -> dict | None:
    """Frame ``k``'s energy budget by name (NaN where not recorded); None without it."""
    if not has_energy(nc):
        return None
    return {name: float(np.ma.filled(nc[name][k], np.nan)) for name in schema.ENERGY_VARIABLES}


def is_legacy(nc) -> bool:
    """Whether ``nc`` (an open netCDF4.Dataset) has the legacy ``time(obs, trajectory)``."""
    return nc["time"].ndim == 2


def static_kinds(nc) -> tuple:
    """The kinds stored in frame 0 only (none in legacy files)."""
    if "static_kinds" not in nc.ncattrs():
        return ()
    return tuple(int(k) for k in np.atleast_1d(nc.getncattr("static_kinds")))


def static_mask(nc) -> np.ndarray:
    """Per particle: True where position and velocity are stored in frame 0 only."""
    kind = np.asarray(nc["kind"][:])
    return np.isin(kind, static_kinds(nc))


#: What a netCDF file holds where a double was never written (``time`` has no _FillValue).
UNWRITTEN = 9.969209968386869e36


def complete_frames(nc) -> int:
    """The frames before the trailing ones whose time is not written (module docstring):
    the frame count of the history, for every reader. Only the last frame can be
    incomplete; a missing time earlier is the value checks' business."""
    times = frame_times(nc)
    # never written: the fill value, or NaN where the reader masked it (legacy rows)
    unwritten = (times == UNWRITTEN) | np.isnan(times)
    k = times.size
    while k and unwritten[k - 1]:
        k -= 1
    return k


def frame_times(nc) -> np.ndarray:
    """The frame times, one per frame (float64)."""
    time = nc["time"]
    if not is_legacy(nc):
        return np.asarray(time[:], dtype=np.float64)
    # Legacy: every existing particle has the frame time. One column, then whole rows
    # only where that particle is missing.
    times = np.array(np.ma.filled(time[:, 0], np.nan), dtype=np.float64)
    for k in np.flatnonzero(np.isnan(times)):
        row = np.ma.filled(time[k, :], np.nan)
        times[k] = np.nanmax(row) if np.isfinite(row).any() else np.nan
    return times


def read_frame(nc, k, dimension) -> Frame:
    """Frame ``k`` of ``nc`` as full per-particle arrays (static values filled in)."""
    def column(name):
        return np.asarray(np.ma.filled(nc[name][k, :], np.nan))

    density = column("density")
    if is_legacy(nc):
        exists = np.isfinite(column("time"))
        time = float(np.nanmax(column("time")))
    else:
        exists = np.isfinite(density)
        time = float(nc["time"][k])
    static = static_mask(nc) if k else np.zeros(exists.size, dtype=bool)

    def vector(names):
        values = np.stack([column(n) for n in names], axis=-1)
        if static.any():
            first = np.stack([np.ma.filled(nc[n][0, :], np.nan) for n in names], axis=-1)
            values[static] = first[static]
        return values

    return Frame(time, exists, vector(schema.POSITION_VARIABLES[dimension]),
                 vector(schema.VELOCITY_VARIABLES[dimension]), density, column("pressure"),
                 read_energy(nc, k))
