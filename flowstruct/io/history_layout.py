"""Present a raw history Dataset (on-disk names) in one layout, whichever was written.

:func:`flowstruct.open_history` calls :func:`normalise` on the Dataset that
``xarray.open_dataset`` returns, before its schema checks. After it, every history looks
like the frames layout (data_schema.md, *Layouts*):

- ``time(obs, trajectory)``; a compact file's ``time(obs)`` is broadcast to it lazily
  (every particle of a frame has the frame's time);
- every per-frame variable holds every particle's value in every frame: a compact file's
  static particles' position and velocity, stored in frame 0 only (``static_kinds``),
  are filled in lazily, frame by frame, from frame 0 (read once, at open).

Nothing else is read at open: the per-frame variables stay lazy (dask, one chunk per
frame), so a lazy ``open_history`` still reads a frame only when it is computed. A file
of the frames layout, or one that is neither (for the schema checks to report), is
returned as it is.
"""

import numpy as np
import xarray as xr

from solver.core import schema

from .errors import HistoryFormatError


def normalise(raw, path=""):
    """``raw`` as the frames layout, static values filled in (a new Dataset
    backed by the same file, closing it when closed; ``raw`` itself is not changed).

    A value that cannot be read (a fletcher32 checksum mismatch, a truncated file) is a
    :class:`flowstruct.HistoryFormatError` naming ``path`` and the variable.
    """
    if "time" not in raw.variables:
        return raw
    if raw.variables["time"].dims != schema.COMPACT_TIME_DIMS:
        return raw
    try:
        out = _with_static_filled(raw)
    except (RuntimeError, OSError) as error:

        raise HistoryFormatError(f"{path}: frame 0 cannot be read ({error}: a damaged "
                                 "chunk, a checksum (fletcher32) mismatch or a truncated "
                                 "file)") from error
    out = out.assign({"time": _time_per_particle(raw)})
    if out is not raw:
        out.set_close(raw.close)  # the new Dataset closes the file
    return out


def _time_per_particle(raw):
    """``time(obs)`` as ``time(obs, trajectory)``, lazily (no fill: every frame has one)."""
    import dask.array as da

    time = raw.variables["time"]
    per_frame = time.chunk({schema.OBS_DIM: 1}).data
    shape = (raw.sizes[schema.OBS_DIM], raw.sizes[schema.TRAJECTORY_DIM])
    data = da.broadcast_to(per_frame[:, None], shape)  # chunks: one frame, every particle
    return xr.Variable((schema.OBS_DIM, schema.TRAJECTORY_DIM), data, time.attrs,
                       time.encoding)


def _with_static_filled(raw):
    """Position and velocity of the static particles taken from frame 0 in every frame."""
    kinds = np.atleast_1d(raw.attrs.get("static_kinds", ())).astype(np.int64)
    if kinds.size == 0 or "kind" not in raw.variables or raw.sizes.get(schema.OBS_DIM, 0) == 0:
        return raw
    static = np.isin(np.asarray(raw.variables["kind"].values), kinds)
    if not static.any():
        return raw
    filled = {}
    for name in schema.COMPONENTS + ("vx", "vy", "vz"):
        var = raw.variables.get(name)
        if var is None or var.dims != (schema.OBS_DIM, schema.TRAJECTORY_DIM):
            continue  # missing or wrong: the schema checks report it
        filled[name] = xr.Variable(var.dims, _filled_lazily(var, static), var.attrs,
                                   var.encoding)
    return raw.assign(filled)


def _filled_lazily(var, static):
    """A dask array of ``var`` (one chunk per frame) with the static columns of frame 0."""
    import dask.array as da

    source = _StaticFilled(var, static)
    return da.from_array(source, chunks=(1, -1), lock=False, asarray=True,
                         meta=np.empty((0, 0), dtype=source.dtype),
                         name=f"static-filled-{da.core.tokenize(source)}")


class _StaticFilled:
    """``var[key]`` with the static particles' columns replaced by frame 0's values."""

    def __init__(self, var, static):
        self.var, self.static = var, static
        self.shape, self.dtype, self.ndim = var.shape, var.dtype, var.ndim
        self.first = np.asarray(var[0, :].values)  # one frame, read once

    def __dask_tokenize__(self):
        return (id(self.var), self.shape, str(self.dtype))

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        values = np.array(self.var[key].values)
        columns = key[1] if len(key) > 1 else slice(None)
        static, first = self.static[columns], self.first[columns]
        if values.ndim == 2:
            values[:, static] = first[static]
        elif values.ndim == 1 and np.ndim(static) == 1:  # one frame, several particles
            values[static] = first[static]
        elif values.ndim == 0 and static:
            values = np.asarray(first, dtype=values.dtype)
        return values
