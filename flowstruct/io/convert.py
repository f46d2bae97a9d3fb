"""Any reader's Dataset written as a particle history (``flowstruct convert``).

:func:`convert` opens another code's output (:func:`flowstruct.open_history`: PySPH,
DualSPHysics, VTK XML series) and :func:`write_history` writes it with the solver's own
writer (:class:`solver.core.history.HistoryWriter`, :mod:`solver.core.schema`), so the file
has the layout of a solver history (``data_schema.md``): CF-1.11 trajectories, chunked by
frame, zlib-compressed, walls (boundary particles that never move) stored once, and
:func:`flowstruct.open_history` reads it as it reads a solver history.

The source's run parameters are kept where the source gives them (``code``,
``code_version``, ``scene``: the case name, ``kernel``, ``smoothing_length``,
``spacing``, ``rho0``, ``c_s``, ...); a parameter the schema requires that the source does
not give is NaN (numbers), 0 (flags) or "" (text), and is listed in the
``unknown_parameters`` attribute. ``domain_lower``/``domain_upper`` are the source's
(e.g. a periodic box) or else the particles' extent over all frames. Frames are read and
written one at a time (bounded memory).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from solver.core import schema
from solver.core.history import HistoryWriter
from solver.core.progress import progress_bar

from .readers.detect import code_version
from ..api import public

__all__ = ["convert", "write_history"]

#: Which code each reader's output comes from (the ``code`` attribute).
_CODES = {"pysph": "PySPH", "dualsphysics": "DualSPHysics", "vtk_xml": "VTK XML",
          "history": "flowstruct"}
#: Required parameters with no value in other codes' output: their stand-in, by type.
_UNKNOWN = {"float": np.nan, "int": 0, "str": "", "int array": None, "float array": None}
#: Attributes a reader adds that are not run parameters of the file written.
_DROPPED = ("title", "source", "history", "Conventions", "featureType", "static_kinds",
            "input_format", "output_precision", "precision", "spacing_note")


class _Moved(Exception):
    """A boundary particle moved (or vanished): walls cannot be stored once."""


def _parameters(ds):
    """The file's attributes: the Dataset's, every required parameter filled in, and
    which of them were not known."""
    attrs = {k: v for k, v in ds.attrs.items() if k not in _DROPPED}
    dimension = int(ds.attrs["dimension"])
    fmt = ds.attrs.get("input_format", "history")
    attrs.setdefault("code", ds.attrs.get("code", _CODES.get(fmt, fmt)))
    attrs.setdefault("scene", _case_name(ds))
    attrs["precision"] = "float64"  # what the readers give, and what is written
    unknown = []
    for spec in schema.PARAMETER_ATTRIBUTES:
        if not spec.required or attrs.get(spec.name) is not None:
            continue
        if spec.name == "periodic":
            attrs["periodic"] = np.zeros(dimension, dtype=np.int32)
        elif spec.name in ("domain_lower", "domain_upper"):
            attrs[spec.name] = np.zeros(dimension)  # set from the particles' extent
            continue
        elif spec.name == "code_version":
            attrs[spec.name] = code_version(ds.attrs) or "unknown"
            if attrs[spec.name] != "unknown":
                continue
        else:
            attrs[spec.name] = _UNKNOWN[spec.type]
        unknown.append(spec.name)
    attrs["unknown_parameters"] = " ".join(unknown)
    for key, value in list(attrs.items()):
        if isinstance(value, (np.ndarray, list, tuple)) and np.asarray(value).dtype.kind \
                not in "iufb":
            attrs[key] = " ".join(map(str, np.ravel(value)))  # e.g. names: as text
    return attrs


def _case_name(ds):
    """The run's name: the reader's, else PySPH's file stem, else the input's folder
    (DualSPHysics' ``<case>_out``, without ``data``)."""
    for key in ("scene", "case", "casename"):
        if ds.attrs.get(key):
            return str(ds.attrs[key])
    title = str(ds.attrs.get("title", ""))
    if title.startswith("PySPH output "):
        return title.removeprefix("PySPH output ")
    origin = Path(ds.encoding.get("source") or "converted")
    if origin.name == "data" or origin.suffix:
        origin = origin.parent if origin.name == "data" else Path(origin.stem)
    return origin.name.removesuffix("_out") or "converted"


def _extent(lower, upper, position):
    finite = position[np.all(np.isfinite(position), axis=1)]
    if finite.size:
        lower = np.minimum(lower, finite.min(axis=0))
        upper = np.maximum(upper, finite.max(axis=0))
    return lower, upper


def _write(ds, path, attrs, static_kinds, names):
    """Write every frame (``static_kinds``: boundary particles stored once); raise
    :class:`_Moved` where a static particle moves. ``names``: the file's title, source
    and compression, ``progress``: whether to show the frames written
    (:func:`solver.core.progress.progress_bar`). Returns the domain's corners."""
    dimension = int(attrs["dimension"])
    kind = np.asarray(ds["kind"].values)
    static = np.isin(kind, static_kinds)
    lower, upper = np.full(dimension, np.inf), np.full(dimension, -np.inf)
    first_static = None
    bar = progress_bar(ds.sizes["time"], "convert", "frame", enabled=names["progress"])
    with bar, HistoryWriter(path, particle_id=np.asarray(ds["particle"].values, dtype=np.int64),
                       mass=ds["mass"].values, kind=kind, dimension=dimension, attrs=attrs,
                       title=names["title"], dtype="float64", static_kinds=static_kinds,
                       compression=names["compression"]) as writer:
        for k in range(ds.sizes["time"]):
            frame = ds.isel(time=k).compute()
            position = np.asarray(frame["position"].values, dtype=np.float64)
            velocity = np.asarray(frame["velocity"].values, dtype=np.float64)
            exists = np.all(np.isfinite(position), axis=1)
            if static.any():
                here = (position[static], velocity[static])
                if first_static is None:
                    first_static = here
                elif not (exists[static].all() and np.array_equal(here[0], first_static[0])
                          and np.array_equal(here[1], first_static[1])):
                    raise _Moved
            lower, upper = _extent(lower, upper, position)
            # Absent particles (NaN position) are stored as absent: NaN everywhere.
            writer.write_frame(float(frame["time"]), position, velocity,
                               frame["density"].values, frame["pressure"].values,
                               exists=exists)
            bar.update(1)
        # Not the solver's source line (the writer's): checks.SOLVER_SOURCE promises a
        # domain the particles stay in, which another code's run never declared.
        extent = {} if names["domain_given"] else {"domain_lower": lower,
                                                   "domain_upper": upper}
        writer.set_attributes({**extent, "source": names["source"]})
    return lower, upper


@public
def write_history(ds, out, *, compression="zlib", progress=False):
    """Write a reader's Dataset (any ``open_history``-shaped Dataset) as a history file.

    Parameters
    ----------
    ds : xarray.Dataset
        Lazy or not (:func:`flowstruct.open_history` of any format); read frame by frame.
    out : path
        The history to write (replaced if it exists: the caller guards it).
    compression : {"zlib", "zstd", None}
        As :class:`solver.core.history.HistoryWriter`.
    progress : bool, default False
        The frames written, on stderr: tqdm on a terminal, a plain line every 10% or 30 s
        in a log (:func:`solver.core.progress.progress_bar`; ``flowstruct convert`` shows
        it unless ``--no-progress``).

    Returns
    -------
    str
        ``out``.

    Notes
    -----
    Boundary particles are stored once (the compact layout's ``static_kinds``) when none
    of them moves or leaves in any frame; otherwise (moving walls, DualSPHysics' floating
    bodies) the file is written again with every particle in every frame.
    """
    out = os.fspath(out)
    attrs = _parameters(ds)
    fmt = ds.attrs.get("input_format", "history")
    origin = ds.encoding.get("source") or ds.attrs.get("source", "")
    names = {"title": f"{attrs['code']} run {attrs['scene']}",
             "source": f"{attrs['code']} output {origin}, converted to a particle history "
                       "by flowstruct convert", "compression": compression,
             "domain_given": "domain_lower" in ds.attrs and "domain_upper" in ds.attrs,
             "progress": progress}
    attrs["converted_from"] = str(origin)
    attrs["source_format"] = fmt
    for static_kinds in (schema.STATIC_KINDS, ()):
        try:
            _write(ds, out, dict(attrs), static_kinds, names)
            return out
        except _Moved:
            continue
    return out


def convert(inputs, out, *, format=None, compression="zlib", progress=False,
            **reader_options):
    """Open any particle output and write it as a history: :func:`write_history` of
    :func:`flowstruct.open_history` ``(inputs, chunks={"time": 1}, format=...,
    **reader_options)``; ``progress`` as for :func:`write_history`. Returns ``out``."""
    from .history import open_history

    ds = open_history(inputs, chunks={"time": 1}, format=format, **reader_options)
    try:
        return write_history(ds, out, compression=compression, progress=progress)
    finally:
        ds.close()
