"""What the PySPH and DualSPHysics readers share: file sets, incompleteness, lazy frames.

Both readers present the Dataset of ``data_schema.md`` ("Other codes' output"), built by
:func:`flowstruct.io.dataset.assemble`; every frame is one :func:`dask.delayed` read of its own
file(s).
"""

from __future__ import annotations

import glob
import os
import warnings

import dask
import dask.array as da
import numpy as np

from solver.core import limits, schema

from ..errors import HistoryFormatError
from ...api import public


@public
class IncompleteOutputError(HistoryFormatError):
    """A set of output files with a missing time or an unreadable file."""


def expand_paths(paths_or_glob, what):
    """Paths from a glob pattern, a path, a directory or a list of them, sorted, unique."""
    if isinstance(paths_or_glob, (str, os.PathLike)):
        items = [paths_or_glob]
    else:
        items = list(paths_or_glob)
    paths = []
    for item in items:
        paths.extend(_expand_one(os.fspath(item), what))
    seen = {}
    for path in paths:
        seen.setdefault(os.path.abspath(path), path)
    if not seen:
        raise FileNotFoundError(f"no {what} files given")
    for path in seen.values():  # a FIFO in a glob would block its reader: refused unopened
        limits.regular_file(path, what, error=HistoryFormatError)
    return list(seen.values())


def _expand_one(item, what):
    """The files of one pattern or path (a directory is refused: say which files)."""
    if any(ch in item for ch in "*?["):
        found = sorted(glob.glob(item))
        if not found:
            raise FileNotFoundError(f"{item}: no {what} files match this pattern")
        return found
    if os.path.isdir(item):
        raise ValueError(f"{item}: is a directory; give a glob pattern of {what} files, "
                         f"e.g. {os.path.join(item, '*')!r}")
    if not os.path.exists(item):
        raise FileNotFoundError(f"{item}: no such {what} file")
    return [item]


def report_incomplete(problems, allow_partial, what):
    """Raise (or, with allow_partial, warn about) missing or unreadable outputs."""
    if not problems:
        return
    message = f"{what} is incomplete:\n  - " + "\n  - ".join(problems)
    if not allow_partial:
        raise IncompleteOutputError(
            message + "\n(allow_partial=True reads the frames that are there)")
    # Called by open_pysph / open_dualsphysics themselves: the warning points at their caller.
    warnings.warn(message + "\n(reading the frames that are there)", stacklevel=3)


def lazy_frames(read, paths_per_frame, n_particle, dimension, token):
    """Dask arrays (time, particle[, space]) from one delayed ``read(paths)`` per frame.

    ``read`` returns ``(position, velocity, density, pressure)`` float64 numpy arrays of
    shapes (particle, space), (particle, space), (particle,), (particle,).
    """
    columns = ([], [], [], [])
    shapes = ((n_particle, dimension), (n_particle, dimension), (n_particle,), (n_particle,))
    for index, paths in enumerate(paths_per_frame):
        frame = dask.delayed(read, pure=True, nout=4)(
            tuple(paths), dask_key_name=f"{token}-read-{index}")
        for column, part, shape in zip(columns, frame, shapes):
            column.append(da.from_delayed(part, shape=shape, dtype=np.float64))
    return tuple(da.stack(column) for column in columns)


def kind_codes():
    """Kind name -> code of the schema (fluid 0, boundary 1, tracer 2)."""
    return {name: getattr(schema, f"KIND_{name.upper()}") for name in schema.KIND_NAMES}


def check_dimension(dimension):
    """``dimension`` as an int, 2 or 3."""
    dimension = int(dimension)
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    return dimension
