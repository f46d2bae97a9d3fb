"""Whether a particle history still reads back whole: every chunk of every variable is
read once, so that HDF5 checks its fletcher32 checksum
(:class:`solver.core.history.HistoryWriter` writes every variable with one;
data_schema.md, *Storage*).

A flipped byte inside a compressed chunk otherwise goes unnoticed until some reader
reaches that frame, and a file extended past it (``--resume``) keeps the damage: a
resumed run verifies the history first (:func:`solver.resume.check_resumable`).
"""

from __future__ import annotations

import numpy as np

from . import layout, schema
from .netcdf_lock import NETCDF_LOCK

#: What netCDF4 raises for a chunk that fails its checksum or does not decompress
#: ("NetCDF: HDF error"), and for a file whose metadata is broken.
READ_ERRORS = (RuntimeError, OSError, ValueError, OverflowError)


def verify_history(path, context: str = "") -> int:
    """Read every variable of every complete frame of the history at ``path`` once.

    Frames after the last complete one (a frame whose time was never written: a run
    killed inside it, :func:`solver.core.layout.complete_frames`) are not read: their
    slots are written again by the run that continues the file.

    Parameters
    ----------
    path : str or os.PathLike
    context : str
        Prefix of the error message (``"--resume"``).

    Returns
    -------
    int
        The number of complete frames.

    Raises
    ------
    ValueError
        One line naming the file, the variable and the frame that does not read back.
    """
    import netCDF4

    prefix = f"{context}: " if context else ""
    with NETCDF_LOCK:
        try:
            ds = netCDF4.Dataset(path)
        except READ_ERRORS as err:
            raise ValueError(f"{prefix}{path} cannot be opened as netCDF ({err}): the file "
                             "is damaged or not a history") from None
        with ds:
            ds.set_auto_mask(False)
            frames = _complete_frames(ds, path, prefix)
            for name, var in ds.variables.items():
                _verify_variable(var, frames, lambda where, err, name=name: ValueError(
                    f"{prefix}{path} is damaged: variable {name!r} {where} does not read "
                    f"back ({err}: a failed checksum or a broken chunk)"))
    return frames


def _complete_frames(ds, path, prefix) -> int:
    try:
        return layout.complete_frames(ds)
    except READ_ERRORS as err:
        raise ValueError(f"{prefix}{path} is damaged: variable 'time' does not read back "
                         f"({err}: a failed checksum or a broken chunk)") from None


def _verify_variable(var, frames, error) -> None:
    """Read ``var`` whole, or frame by frame (of ``frames``) along the ``obs`` dimension,
    so that a failure names its frame; raise ``error(where, err)``."""
    if not var.dimensions or var.dimensions[0] != schema.OBS_DIM:
        try:
            np.asarray(var[...])
        except READ_ERRORS as err:
            raise error("(not per frame)", err) from None
        return
    for k in range(min(frames, var.shape[0])):
        try:
            np.asarray(var[k, ...])
        except READ_ERRORS as err:
            raise error(f"of frame {k}", err) from None
