"""VTK XML particle series (``.vtu``/``.vtp`` files or a ``.pvd``) as a flowstruct Dataset.

Codes such as SPHinXsys and GPUSPH, and ``flowstruct export-vtk`` itself, write their
particles as VTK XML point files, one per output time (and body), often listed in a
ParaView ``.pvd`` collection. :func:`open_vtk_xml` returns the Dataset of
:func:`flowstruct.open_history` (``data_schema.md``, "Datasets from other codes"), lazily:
the first frame's files are read at opening, every frame is then one :func:`dask.delayed`
read of its own file(s).

Which point array is which quantity: :data:`FIELD_NAMES` lists the names recognised
(compared without case, spaces and underscores); ``fields=`` names others. What the files
cannot say is given as keywords: ``kernel`` (never in the files), ``smoothing_length``
(unless an ``h`` array is there), ``times`` / ``time_out`` (unless the ``.pvd`` or a
``TimeValue`` field gives them), ``dimension`` (else 2 where every z is the same).
"""

from __future__ import annotations

import glob
import os
import re

import dask
import numpy as np

from solver.core import schema

from ..dataset import assemble
from ..errors import HistoryFormatError
from ._common import check_dimension, expand_paths, kind_codes, lazy_frames
from .vtk_xml_file import read_pvd, read_vtk_xml
from ...api import public

__all__ = ["FIELD_NAMES", "open_vtk_xml"]

#: Quantity -> point-array names that mean it (compared lower case, without spaces and
#: underscores): flowstruct's own export (velocity, density, pressure, mass, kind,
#: particle), DualSPHysics' (Vel, Rhop, Press, Type, Idp), GPUSPH's (Velocity, Density,
#: Pressure, Mass, Part type, Part id) and SPHinXsys' (Velocity, Density, Pressure,
#: Mass, SortedParticleID/OriginalID) names. Positions are always the file's Points.
FIELD_NAMES = {
    "velocity": ("velocity", "vel", "velocities"),
    "density": ("density", "rho", "rhop"),
    "pressure": ("pressure", "press", "p"),
    "mass": ("mass", "m"),
    "h": ("h", "smoothinglength", "hsml"),
    "kind": ("kind", "type", "parttype", "particletype"),
    "id": ("particle", "id", "idp", "partid", "particleid", "originalid", "globalid"),
}
_TIME_FIELDS = ("timevalue", "time")
_SERIES = re.compile(r"^(?P<set>.*?)_?(?P<number>\d+)\.(?P<ext>vtu|vtp)$", re.IGNORECASE)
_BOUNDARY_WORDS = ("boundary", "solid", "wall", "obstacle", "tank", "bound")


def _key(name):
    return re.sub(r"[\s_]+", "", name).lower()


def _field_map(names, fields, path):
    """Quantity -> array name in the file, from ``fields`` (quantity -> name) first."""
    fields = dict(fields or {})
    unknown = sorted(set(fields) - set(FIELD_NAMES))
    if unknown:
        raise ValueError(f"fields: unknown quantity {unknown}; expected {sorted(FIELD_NAMES)}")
    by_key = {_key(n): n for n in names}
    chosen = {}
    for quantity, aliases in FIELD_NAMES.items():
        if quantity in fields:
            if fields[quantity] not in names:
                raise HistoryFormatError(f"{path}: fields[{quantity!r}] = "
                                         f"{fields[quantity]!r} is not a point array "
                                         f"(has {sorted(names)})")
            chosen[quantity] = fields[quantity]
            continue
        match = next((by_key[_key(a)] for a in aliases if _key(a) in by_key), None)
        if match is not None:
            chosen[quantity] = match
    for quantity in ("velocity", "density"):
        if quantity not in chosen:
            raise HistoryFormatError(
                f"{path}: no {quantity} array (looked for {', '.join(FIELD_NAMES[quantity])} "
                f"among {sorted(names)}); name it with fields={{{quantity!r}: 'ARRAY'}} "
                f"(flowstruct CLI: --reader-option fields.{quantity}=ARRAY)")
    return chosen


def _frames(paths):
    """[(time or NaN, [files of the frame])] from a .pvd or from series file names."""
    if len(paths) == 1 and paths[0].lower().endswith(".pvd"):
        frames = {}
        for time, _, file in read_pvd(paths[0]):
            frames.setdefault(time, []).append(file)
        return sorted(frames.items(), key=lambda item: item[0])
    sets = {}
    for path in paths:
        match = _SERIES.match(os.path.basename(path))
        if match is None:
            if len(paths) == 1:
                return [(np.nan, [path])]
            raise HistoryFormatError(f"{path}: not named like a series (<name>_<number>.vtu "
                                     "or .vtp); give a .pvd, or one file")
        sets.setdefault(match["set"], {})[int(match["number"])] = path
    numbers = sorted(set().union(*[set(s) for s in sets.values()]))
    lacking = [(name, n) for name, s in sets.items() for n in numbers if n not in s]
    if lacking:
        raise HistoryFormatError(f"{paths[0]}: series {lacking[0][0]!r} has no file "
                                 f"number {lacking[0][1]} that another series has")
    return [(np.nan, [sets[name][n] for name in sorted(sets)]) for n in numbers]


def _times(frames, field_times, times, time_out, path):
    """One time per frame: ``times``, else the .pvd's / TimeValue, else k * time_out."""
    if times is not None:
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if times.shape != (len(frames),):
            raise ValueError(f"times: {times.size} values for {len(frames)} frames")
    elif not np.isnan([t for t, _ in frames]).any():
        times = np.array([t for t, _ in frames], dtype=np.float64)
    elif field_times is not None:
        times = np.asarray(field_times, dtype=np.float64)
    elif time_out is not None:
        times = np.arange(len(frames), dtype=np.float64) * float(time_out)
    elif len(frames) == 1:
        times = np.zeros(1)
    else:
        raise ValueError(f"{path}: the files hold no time (no .pvd timestep, no TimeValue "
                         "field): give times= (one per frame) or time_out= (the output "
                         "interval [s]; CLI: --reader-option time_out=0.01)")
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"{path}: frame times {times[:5].tolist()}... do not increase")
    return times


def _file_time(path):
    _, _, field_data = read_vtk_xml(path)
    for name, values in field_data.items():
        if _key(name) in _TIME_FIELDS and np.size(values) == 1:
            return float(np.ravel(values)[0])
    return None


def _kinds(first_files, data, chosen, kinds):
    """Kind codes of the first frame's particles: the kind array (its codes mapped by
    ``kinds``, code -> name), else each file's series name (fluid unless it names a wall)."""
    codes = kind_codes()
    if "kind" in chosen:
        raw = np.concatenate([np.asarray(d[chosen["kind"]]).ravel() for d in data]).astype(int)
        mapping = {int(k): codes.get(v, v) for k, v in (kinds or {}).items()}
        out = np.array([mapping.get(v, v) for v in raw.tolist()], dtype=np.int64)
        bad = sorted(set(np.unique(out).tolist()) - set(schema.KIND_VALUES))
        if bad:
            raise HistoryFormatError(
                f"{first_files[0]}: array {chosen['kind']!r} has code(s) {bad}, not "
                f"flowstruct's {dict(zip(schema.KIND_VALUES, schema.KIND_NAMES))}; pass "
                "kinds={CODE: 'fluid' or 'boundary'}")
        return out.astype(np.int8)
    parts = []
    for file, d in zip(first_files, data):
        name = os.path.basename(file)
        series = _SERIES.match(name)
        given = (kinds or {}).get(series["set"] if series else name, (kinds or {}).get(name))
        kind = codes.get(given, given)
        name = name.lower()
        if kind is None:
            boundary = any(word in name for word in _BOUNDARY_WORDS)
            kind = schema.KIND_BOUNDARY if boundary else schema.KIND_FLUID
        parts.append(np.full(len(d["__points"]), kind, dtype=np.int8))
    return np.concatenate(parts)


def _read_files(files):
    data = []
    for file in files:
        points, point_data, _ = read_vtk_xml(file)
        point_data["__points"] = points
        data.append(point_data)
    return data


def _first_frame(files, fields, kinds, dimension):
    """What the first frame fixes: the field map, ids, kinds, masses, h, dimension, axes."""
    data = _read_files(files)
    names = set.intersection(*[set(d) - {"__points"} for d in data])
    chosen = _field_map(names, fields, files[0])
    points = np.concatenate([d["__points"] for d in data])
    if "id" in chosen:
        ids = np.concatenate([np.asarray(d[chosen["id"]]).ravel() for d in data])
        ids = ids.astype(np.int64)
        if np.unique(ids).size != ids.size:
            raise HistoryFormatError(f"{files[0]}: array {chosen['id']!r} repeats ids")
    else:
        ids = np.arange(points.shape[0], dtype=np.int64)
    if dimension is None:
        dimension = 2 if np.ptp(points[:, 2]) == 0 else 3
    dimension = check_dimension(dimension)
    # A 2D run in the x-z plane (every y the same, z varying) keeps x and z.
    axes = [0, 1, 2][:dimension]
    if dimension == 2 and np.ptp(points[:, 2]) > 0 and np.ptp(points[:, 1]) == 0:
        axes = [0, 2]
    first = {"data": data, "chosen": chosen, "ids": ids, "dimension": dimension,
             "axes": axes, "kind": _kinds(files, data, chosen, kinds)}
    return first


def _read_vtk_frame(paths, layout):
    """One frame: (position, velocity, density, pressure) in the layout's particle order,
    NaN for particles absent from this frame (aligned by id where the files have ids)."""
    data = _read_files(paths)
    chosen, ids, axes = layout["chosen"], layout["ids"], layout["axes"]
    n, dimension = ids.size, layout["dimension"]
    points = np.concatenate([d["__points"] for d in data])
    if "id" in chosen:
        file_ids = np.concatenate([np.asarray(d[chosen["id"]]).ravel() for d in data])
        rows = np.searchsorted(layout["sorted_ids"], file_ids.astype(np.int64))
        rows = np.minimum(rows, n - 1)
        if np.any(layout["sorted_ids"][rows] != file_ids):
            raise HistoryFormatError(f"{paths[0]}: particle ids not in the first frame "
                                     f"({layout['first']}); flowstruct takes its particles")
        rows = layout["id_order"][rows]
    else:
        if points.shape[0] != n:
            raise HistoryFormatError(f"{paths[0]}: {points.shape[0]} points, the first frame "
                                     f"has {n}, and no id array aligns them")
        rows = np.arange(n)
    position = np.full((n, dimension), np.nan)
    velocity = np.full((n, dimension), np.nan)
    density = np.full(n, np.nan)
    pressure = np.full(n, np.nan)
    position[rows] = points[:, axes]
    vel = np.concatenate([np.asarray(d[chosen["velocity"]], dtype=np.float64) for d in data])
    velocity[rows] = np.pad(vel.reshape(len(rows), -1), ((0, 0), (0, 3)))[:, axes]
    density[rows] = np.concatenate([np.ravel(d[chosen["density"]]) for d in data])
    if "pressure" in chosen:
        pressure[rows] = np.concatenate([np.ravel(d[chosen["pressure"]]) for d in data])
    return position, velocity, density, pressure


def _read_vtk_frame_task(args):
    paths, layout = args
    return _read_vtk_frame(paths, layout)


def _per_particle(first, name, default, what, path):
    """A per-particle array of the first frame, else ``default`` (None: refused)."""
    chosen = first["chosen"]
    if name in chosen:
        values = np.concatenate([np.ravel(d[chosen[name]]) for d in first["data"]])
        return values.astype(np.float64)
    if default is None:
        raise ValueError(f"{path}: {what}")
    return default


def _smoothing_length(first, smoothing_length, path):
    if smoothing_length is not None:
        return float(smoothing_length)
    h = _per_particle(first, "h", None, (
        "no smoothing length: no h array (looked for " + ", ".join(FIELD_NAMES["h"])
        + "); give smoothing_length= [m] (CLI: --reader-option smoothing_length=0.026)"), path)
    fluid = h[first["kind"] == schema.KIND_FLUID]
    if fluid.size == 0 or not np.allclose(fluid, fluid[0], rtol=1e-6, atol=0):
        raise ValueError(f"{path}: the fluid's h varies or is absent; flowstruct uses one h: "
                         "give smoothing_length=")
    return float(fluid[0])


@public
def open_vtk_xml(paths_or_glob, *, kernel=None, smoothing_length=None, dimension=None,
                 spacing=None, rho0=None, times=None, time_out=None, fields=None, kinds=None,
                 code=None):
    """Open a VTK XML particle series (``.pvd``, or ``.vtu``/``.vtp`` files) as a Dataset.

    Parameters
    ----------
    paths_or_glob : str, path or list of them
        A ``.pvd`` collection (its files are the frames, several parts of one time
        joined), or ``.vtu``/``.vtp`` files, a glob or a folder of them: files named
        ``<series>_<number>.vtu`` are frames by number, several series (bodies) joined.
    kernel : str
        flowstruct kernel name ("wendland_c2", "cubic_spline"): VTK files do not record it.
    smoothing_length : float, optional
        h [m]. Default: the ``h`` array (:data:`FIELD_NAMES`), one value for the fluid.
    dimension : {2, 3}, optional
        Default: 2 where every point has the same z (then x, y), else 3. A 2D run in
        the x-z plane (y constant) keeps x and z.
    spacing : float, optional
        Particle spacing dx [m]. Default: estimated as ``(m / rho)^(1/dimension)`` of the
        fluid in the first frame (``spacing_note`` says so).
    rho0 : float, optional
        Reference density: masses ``rho0 dx^dimension`` when there is no mass array.
    times, time_out : array or float, optional
        One time per frame, or the output interval; default the ``.pvd``'s timesteps, else
        each file's ``TimeValue`` field.
    fields : dict, optional
        Quantity (a key of :data:`FIELD_NAMES`) -> point-array name, for names not listed.
    kinds : dict, optional
        Kind-array code -> "fluid"/"boundary"/"tracer" (codes 0, 1, 2 are flowstruct's
        own), or, without a kind array, file name -> kind. Default: files whose name has
        boundary/wall/solid/obstacle/tank are boundary, others fluid.
    code : str, optional
        The code that wrote the files (the ``code`` attribute), e.g. "SPHinXsys".

    Returns
    -------
    xarray.Dataset
        As :func:`flowstruct.open_history` (dask-backed, one chunk per frame). Particles
        are the first frame's, in id order where there is an id array (absent later: NaN).
    """
    paths = _vtk_paths(paths_or_glob)
    frames = _frames(paths)
    first_files = frames[0][1]
    if kernel is None:
        raise ValueError(f"{first_files[0]}: VTK files do not record the SPH kernel: give "
                         "kernel= ('wendland_c2' or 'cubic_spline'; CLI: --reader-option "
                         "kernel=wendland_c2)")
    field_times = None
    if times is None and np.isnan([t for t, _ in frames]).any() and time_out is None:
        found = [_file_time(files[0]) for _, files in frames]
        field_times = None if None in found else found
    times = _times(frames, field_times, times, time_out, first_files[0])
    first = _first_frame(first_files, fields, kinds, dimension)
    dimension, ids = first["dimension"], first["ids"]
    density0 = _per_particle(first, "density", None, "no density", first_files[0])
    default_mass = None
    if rho0 is not None and spacing is not None:
        default_mass = np.full(ids.size, float(rho0) * float(spacing) ** dimension)
    mass = _per_particle(first, "mass", default_mass, (
        "no mass array: give rho0= and spacing= (masses rho0 dx^dimension) or name the "
        "array with fields={'mass': 'ARRAY'}"), first_files[0])
    h = _smoothing_length(first, smoothing_length, first_files[0])
    fluid = first["kind"] == schema.KIND_FLUID
    volume = mass[fluid] / density0[fluid]
    attrs = _attrs(paths, {"kernel": kernel, "dimension": dimension, "h": h,
                           "spacing": spacing, "code": code}, volume)
    order = np.argsort(ids, kind="stable")
    layout = {"chosen": first["chosen"], "ids": ids, "sorted_ids": ids[order],
              "id_order": order, "axes": first["axes"], "dimension": dimension,
              "first": first_files[0]}
    token = dask.base.tokenize("vtk_xml", [f for _, fs in frames for f in fs],
                               [os.path.getmtime(f) for _, fs in frames for f in fs], dimension)
    position, velocity, density, pressure = lazy_frames(
        _read_vtk_frame_task, [(tuple(files), layout) for _, files in frames], ids.size,
        dimension, f"open_vtk_xml-{token}")
    return assemble(
        time=times, particle=ids, position=position, velocity=velocity, density=density,
        pressure=pressure, mass=mass, kind=first["kind"], parent=None, dimension=dimension,
        attrs=attrs)


def _attrs(paths, given, volume):
    """The Dataset's attributes; ``volume``: m / rho of the fluid in frame 0, for a
    spacing not ``given``."""
    dimension, spacing, code = given["dimension"], given["spacing"], given["code"]
    attrs = {
        "title": f"VTK XML particle series {os.path.basename(paths[0])}",
        "source": f"VTK XML files {paths[0]}{' ...' if len(paths) > 1 else ''}, read by "
                  "flowstruct.open_vtk_xml",
        "kernel": str(given["kernel"]),
        "dimension": dimension,
        "smoothing_length": float(given["h"]),
        "precision": "float64",
    }
    if spacing is None and volume.size:
        spacing = float(np.median(volume) ** (1.0 / dimension))
        attrs["spacing_note"] = "estimated as (m/rho)^(1/dimension) of the fluid in frame 0"
    if spacing is not None:
        attrs["spacing"] = float(spacing)
    if code:
        attrs["code"] = str(code)
    return attrs


def _vtk_paths(paths_or_glob):
    """The files: a .pvd, or .vtu/.vtp files (a folder: its .pvd if it has one)."""
    if isinstance(paths_or_glob, (str, os.PathLike)) and os.path.isdir(paths_or_glob):
        folder = os.fspath(paths_or_glob)
        pvd = sorted(glob.glob(os.path.join(folder, "*.pvd")))
        if len(pvd) == 1:
            return pvd
        found = sorted(glob.glob(os.path.join(folder, "*.vt[up]")))
        if not found:
            raise FileNotFoundError(f"{folder}: no .pvd, .vtu or .vtp files")
        return found
    return expand_paths(paths_or_glob, "VTK XML")
