"""DualSPHysics particle files (PartVTK's legacy VTK or CSV) as a flowstruct Dataset.

:func:`open_dualsphysics` returns the Dataset of :func:`flowstruct.open_history`
(``data_schema.md``, "Other codes' output"), lazily: at opening only the files of the
first part are read (particle ids, types, masses); every part (output time) is then one
:func:`dask.delayed` read of its file(s). A set with a missing part raises
:class:`~flowstruct.io.readers.IncompleteOutputError` unless ``allow_partial=True``.
"""

from __future__ import annotations

import math
import os
import re

import dask
import numpy as np

from solver.core import schema

from ..dataset import assemble
from ..errors import HistoryFormatError
from ._common import check_dimension, expand_paths, lazy_frames, report_incomplete
from .dualsphysics_bi4 import (check_given_constants, dsph_kernel, find_bi4_parts,
                               open_dualsphysics_bi4)
from .legacy_vtk import read_legacy_vtk
from ...api import public

__all__ = ["DSPH_TYPE_FLUID", "open_dualsphysics"]

_DSPH_NAME = re.compile(r"^(?P<set>.*?)_?(?P<part>\d+)\.(?P<ext>vtk|csv)$", re.IGNORECASE)

#: DualSPHysics particle Type (src/source/JParticlesDef.h): 0 fixed, 1 moving, 2 floating
#: boundary, 3 fluid.
DSPH_TYPE_FLUID = 3

def _read_dsph_csv(path):
    """The columns of a PartVTK CSV file as (points (n, 3), point data) like the VTK."""
    with open(path, "r", errors="replace") as f:
        lines = f.read().splitlines()
    header_row = next((i for i, text in enumerate(lines) if text.lstrip().startswith("Pos.x")),
                      None)
    if header_row is None:
        raise HistoryFormatError(f"{path}: no header line starting 'Pos.x' (a PartVTK "
                                 "-savecsv file has 'Pos.x [m];Pos.y [m];Pos.z [m];...')")
    header = lines[header_row]
    sep = ";" if ";" in header else ","
    names = [re.sub(r"\s*\[.*?\]\s*$", "", field).strip() for field in header.split(sep)]
    while names and not names[-1]:
        names.pop()  # the separator after every field, the last included
    try:
        # numpy's C parser; the separator after the last field is an empty column, not read.
        table = np.loadtxt(lines[header_row + 1:], delimiter=sep, usecols=range(len(names)),
                           dtype=np.float64, ndmin=2)
    except ValueError as error:
        raise HistoryFormatError(
            f"{path}: {error} (expected {len(names)} numbers per line after the header line "
            f"{header_row + 1}; a truncated or damaged file?)") from error
    columns = {name: table[:, i] for i, name in enumerate(names)}
    if not all(f"Pos.{c}" in columns for c in "xyz"):
        raise HistoryFormatError(f"{path}: needs columns Pos.x, Pos.y, Pos.z; has {names}")
    points = np.column_stack([columns.pop(f"Pos.{c}") for c in "xyz"])
    point_data = {}
    for name in list(columns):
        base, _, axis = name.rpartition(".")
        if axis in ("x", "y", "z") and base and all(f"{base}.{c}" in columns for c in "xyz"):
            point_data[base] = np.column_stack([columns.pop(f"{base}.{c}") for c in "xyz"])
    point_data.update(columns)
    return points, point_data


def _read_dsph_file(path):
    points, point_data = (read_legacy_vtk(path) if path.lower().endswith(".vtk")
                          else _read_dsph_csv(path))
    fields = {name.lower(): values for name, values in point_data.items()}
    if "rhop" not in fields and "rho" in fields:
        fields["rhop"] = fields["rho"]  # DualSPHysics 5.2+ calls density "Rho"
    missing = [name for name in ("idp", "vel", "rhop", "type") if name not in fields]
    if missing:
        raise HistoryFormatError(
            f"{path}: missing variable(s) {missing} (has {sorted(point_data)}); export with "
            "PartVTK -vars:+idp,+vel,+rhop,+type[,+press,+mass]")
    fields["pos"] = points
    return fields


def _read_dsph_frame(paths, layout):
    ids, dimension, n = layout["ids"], layout["dimension"], len(layout["ids"])
    position = np.full((n, dimension), np.nan)
    velocity = np.full((n, dimension), np.nan)
    density = np.full(n, np.nan)
    pressure = np.full(n, np.nan)
    axes = layout["axes"]
    seen = np.zeros(n, dtype=bool)
    for path in paths:
        fields = _read_dsph_file(path)
        idp = fields["idp"].astype(np.int64)
        rows = np.searchsorted(ids, idp)
        rows = np.minimum(rows, n - 1)
        unknown = ids[rows] != idp
        if np.any(unknown):
            raise HistoryFormatError(
                f"{path}: {int(unknown.sum())} particle id(s) (Idp, e.g. {idp[unknown][0]}) "
                f"that are not in the first part ({layout['first']}); flowstruct takes the "
                "particles of the first part")
        if np.any(seen[rows]) or np.unique(rows).size != rows.size:
            raise HistoryFormatError(f"{path}: particle ids (Idp) repeated within the part")
        seen[rows] = True
        position[rows] = fields["pos"][:, axes]
        velocity[rows] = fields["vel"][:, axes]
        density[rows] = fields["rhop"]
        if "press" in fields:
            pressure[rows] = fields["press"]
    return position, velocity, density, pressure


def _read_dsph_frame_task(args):
    paths, layout = args
    return _read_dsph_frame(paths, layout)



@public
def open_dualsphysics(paths_or_glob, *, kernel=None, spacing=None, smoothing_length=None,
                      coefh=None, time_out=None, times=None, rho0=None, dimension=None,
                      allow_partial=False):
    """Open DualSPHysics output (``.bi4`` or PartVTK files) as a flowstruct Dataset, lazily.

    DualSPHysics' own ``.bi4`` output (a ``data/`` folder, the ``<case>_out`` folder above
    it, or ``Part_XXXX.bi4`` files) is read by
    :func:`~flowstruct.io.readers.dualsphysics_bi4.open_dualsphysics_bi4`, which takes Dp, H,
    the times, counts and masses from the files and the kernel from the run's ``Run.out``
    or XML: then only ``kernel`` (where the run's record is absent), ``dimension`` and
    ``allow_partial`` apply, and ``spacing``, ``smoothing_length``, ``coefh``, ``rho0``
    given must agree with the files. What follows is for PartVTK's files.

    Parameters
    ----------
    paths_or_glob : str, path or list of them
        PartVTK output, one file per part (output time) and set: ``-savevtk`` legacy VTK
        (``PartFluid_0000.vtk``, ...) or ``-savecsv`` CSV files (``;`` or ``,``
        separated). Several sets (e.g. ``["out/PartFluid_*.vtk", "out/PartBound_*.vtk"]``)
        are joined part by part. The files need the variables idp, vel, rhop (or rho) and
        type; press and mass are used when present.
    kernel : str
        The run's kernel (the files do not record it): "wendland_c2" or "cubic_spline", or
        DualSPHysics' names "Wendland" / "Cubic". Required for PartVTK files.
    spacing : float
        The run's particle spacing dp [m]. Required for PartVTK files.
    smoothing_length, coefh : float
        h [m], or DualSPHysics' ``coefh`` from which ``h = coefh sqrt(3 dp^2)`` (3D) or
        ``coefh sqrt(2 dp^2)`` (2D), as DualSPHysics computes it. One of them is needed.
    time_out, times : float or array
        The files hold no time: either the output interval TimeOut [s] (part k is at
        ``k * time_out``) or one time per part.
    rho0 : float, optional
        Reference density, for the masses ``rho0 dp^dimension`` when the files hold no
        mass (DualSPHysics' GenCase gives every particle this mass).
    dimension : {2, 3}, optional
        Default: 2 if every particle of the first part has the same y (DualSPHysics' 2D
        runs lie in the x-z plane), else 3. In 2D, flowstruct's (x, y) are DualSPHysics'
        (x, z), for positions and velocities.
    allow_partial : bool
        Read a set with missing parts (a gap in the numbers, or a set lacking a part that
        another has) with a warning rather than raising :class:`IncompleteOutputError`.

    Returns
    -------
    xarray.Dataset
        As :func:`flowstruct.open_history`. Particles are those of the first part, by
        Idp; one excluded later (PartOut) is NaN from then on. Type 3 is fluid, 0-2
        (fixed, moving, floating) boundary.
    """
    if find_bi4_parts(paths_or_glob):  # DualSPHysics' own output: the numbers are in it
        return _open_bi4(paths_or_glob, kernel, dimension, allow_partial, {
            "spacing": spacing, "smoothing_length": smoothing_length, "coefh": coefh,
            "rho0": rho0, "time_out": time_out, "times": times})
    if kernel is None or spacing is None:
        raise ValueError("PartVTK files do not record the kernel or the spacing: give "
                         "kernel= (\"wendland_c2\" or \"cubic_spline\") and spacing= (dp [m])")
    paths = expand_paths(paths_or_glob, "DualSPHysics")
    kernel_name = dsph_kernel(kernel)
    spacing = float(spacing)
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    sets, exts = _dsph_sets(paths)
    parts, problems = _dsph_parts(sets, paths)
    report_incomplete(problems, allow_partial,
                      f"DualSPHysics output ({', '.join(sorted(sets))})")
    bad = {p for p in paths if os.path.getsize(p) == 0}
    parts = [p for p in parts if all(p in files and files[p] not in bad
                                     for files in sets.values())]
    if not parts:
        raise HistoryFormatError(f"{paths[0]}: no part has every set's file")
    times = _dsph_times(parts, times, time_out)

    first_paths = [files[parts[0]] for _, files in sorted(sets.items())]
    first = _dsph_first_part(first_paths, parts[0], dimension)
    dimension = first["dimension"]
    mass = _dsph_mass(first, rho0, spacing, first_paths[0])
    if smoothing_length is None:
        if coefh is None:
            raise ValueError("give smoothing_length= (h [m]) or coefh= (DualSPHysics' "
                             "CoefH, h = coefh sqrt(dimension) dp)")
        smoothing_length = float(coefh) * math.sqrt(dimension * spacing**2)
    ids, axes = first["ids"], first["axes"]
    layout = {"ids": ids, "dimension": dimension, "axes": axes, "first": first_paths[0]}
    frame_paths = [tuple(files[p] for _, files in sorted(sets.items())) for p in parts]
    token = dask.base.tokenize("dualsphysics", frame_paths,
                               [os.path.getmtime(p) for ps in frame_paths for p in ps], axes)
    position, velocity, density, pressure = lazy_frames(
        _read_dsph_frame_task, [(ps, layout) for ps in frame_paths], ids.size, dimension,
        f"open_dualsphysics-{token}")
    attrs = {
        "title": "DualSPHysics output",
        "source": "DualSPHysics PartVTK files " + ", ".join(
            f"{k}_*.{'/'.join(sorted(exts))}" for k in sorted(sets))
        + ", read by flowstruct.open_dualsphysics",
        "kernel": kernel_name,
        "dimension": dimension,
        "smoothing_length": float(smoothing_length),
        "spacing": spacing,
        "precision": "float64",
        "dualsphysics_parts": np.asarray(parts, dtype=np.int64),
    }
    if rho0 is not None:
        attrs["rho0"] = float(rho0)
    return assemble(
        time=times, particle=ids, position=position, velocity=velocity, density=density,
        pressure=pressure, mass=mass, kind=first["kind"], parent=None, dimension=dimension,
        attrs=attrs)


def _open_bi4(paths, kernel, dimension, allow_partial, given):
    """The ``.bi4`` run, with the PartVTK numbers given checked against the files'."""
    ds = open_dualsphysics_bi4(paths, kernel=kernel, dimension=dimension,
                               allow_partial=allow_partial)
    check_given_constants(ds, **given)
    return ds


def _dsph_sets(paths):
    """{set (directory/name): {part: path}} and the file extensions, from the file names."""
    sets, exts = {}, set()
    for path in paths:
        match = _DSPH_NAME.match(os.path.basename(path))
        if not match:
            raise HistoryFormatError(f"{path}: not named like PartVTK output "
                                     "(<name>_<part>.vtk or .csv, e.g. PartFluid_0000.vtk)")
        exts.add(match["ext"].lower())
        key = os.path.join(os.path.dirname(os.path.abspath(path)), match["set"])
        part = int(match["part"])
        if part in sets.setdefault(key, {}):
            raise HistoryFormatError(f"{path}: part {part} given twice for set {key}")
        sets[key][part] = path
    return sets, exts


def _dsph_parts(sets, paths):
    """Every part number any set has, and the problems: parts missing in a set (a gap in
    the numbers or a part another set has) and empty files."""
    parts = sorted(set().union(*[set(s) for s in sets.values()]))
    problems = []
    expected = range(parts[0], parts[-1] + 1)
    for key, files in sorted(sets.items()):
        absent = [p for p in expected if p not in files]
        if absent:
            problems.append(f"{key}_*: part(s) {absent} missing (have {parts[0]}-{parts[-1]})")
    for path in paths:
        if os.path.getsize(path) == 0:
            problems.append(f"{path}: empty file")
    return parts, problems


def _dsph_times(parts, times, time_out):
    """One time per part: ``times`` as given, else ``part * time_out``."""
    if times is not None:
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if times.shape != (len(parts),):
            raise ValueError(f"times: {times.size} values for {len(parts)} parts {parts}")
    elif time_out is not None:
        times = np.asarray(parts, dtype=np.float64) * float(time_out)
    else:
        raise ValueError("PartVTK files hold no time: give time_out= (the run's TimeOut [s]) "
                         "or times= (one per part)")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times must increase from part to part")
    return times


def _dsph_first_part(first_paths, part, dimension):
    """The particles of the first part: ids (sorted Idp), kinds, dimension and axes.

    Returns a dict with ``ids``, ``order`` (file rows -> sorted ids), ``kind``,
    ``dimension``, ``axes`` (DualSPHysics' axes kept: x, z in 2D) and ``files`` (the
    fields of each file).
    """
    files = [_read_dsph_file(p) for p in first_paths]
    idp = np.concatenate([f["idp"].astype(np.int64) for f in files])
    if np.unique(idp).size != idp.size:
        raise HistoryFormatError(f"{first_paths}: particle ids (Idp) repeat across the files "
                                 f"of part {part} (the same particles in two sets?)")
    order = np.argsort(idp)
    types = np.concatenate([f["type"] for f in files]).astype(np.int64)[order]
    if np.any((types < 0) | (types > DSPH_TYPE_FLUID)):
        raise HistoryFormatError(f"{first_paths}: Type outside 0-3 (fixed, moving, floating, "
                                 "fluid; JParticlesDef.h)")
    kind = np.where(types == DSPH_TYPE_FLUID, schema.KIND_FLUID, schema.KIND_BOUNDARY).astype(
        np.int8)
    if dimension is None:
        # DualSPHysics' 2D runs lie in the x-z plane: every y the same.
        pos = np.concatenate([f["pos"] for f in files])
        dimension = 2 if np.ptp(pos[:, 1]) == 0 else 3
    dimension = check_dimension(dimension)
    return {"ids": idp[order], "order": order, "kind": kind, "dimension": dimension,
            "axes": [0, 2] if dimension == 2 else [0, 1, 2], "files": files}


def _dsph_mass(first, rho0, spacing, first_path):
    """Masses from the files' Mass, else ``rho0 dp^dimension`` (GenCase's masses)."""
    files = first["files"]
    if "mass" in files[0]:
        return np.concatenate([f["mass"] for f in files])[first["order"]]
    if rho0 is not None:
        return np.full(first["ids"].size, float(rho0) * spacing ** first["dimension"])
    raise ValueError(f"{first_path}: no Mass in the files: give rho0= (masses are "
                     "rho0 dp^dimension) or export with -vars:+mass")
