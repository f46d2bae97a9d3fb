"""Other codes' particle output as flowstruct Datasets: PySPH and DualSPHysics.

:func:`open_pysph` and :func:`open_dualsphysics` return the Dataset that
:func:`flowstruct.open_history` gives (dimensions ``time``, ``particle``, ``space``;
``kind`` 0 fluid / 1 boundary; attributes ``kernel``, ``smoothing_length``,
``dimension``, ``spacing``), so everything downstream (VGT, invariants, classes, Q-R
PDFs, VTK export) runs on it unchanged.

Both read lazily: at opening, only the first output file is read (for the particle ids,
masses, kinds and the constants), plus, for PySPH HDF5, each file's header (its time and
array sizes; no particle data). Every frame is a :func:`dask.delayed` read of its own
file(s), so nothing else is read until computed, one file per frame task.

Bad input is refused with a :class:`~flowstruct.io.HistoryFormatError` that names the
file and what was wrong; a set of files with a missing output time or an unreadable
(e.g. truncated) file raises :class:`IncompleteOutputError` unless
``allow_partial=True``, in which case it is reported as a warning and the readable frames
are used.
"""

from __future__ import annotations

import glob
import itertools
import json
import math
import os
import re
import warnings

import dask
import dask.array as da
import numpy as np

from solver.core import schema

from .io import HistoryFormatError, _assemble

__all__ = [
    "PYSPH_KERNELS",
    "IncompleteOutputError",
    "open_dualsphysics",
    "open_pysph",
]


class IncompleteOutputError(HistoryFormatError):
    """A set of output files with a missing time or an unreadable file."""


# -- shared ----------------------------------------------------------------------------------


def _expand(paths_or_glob, what):
    """Paths from a glob pattern, a path, a directory or a list of them, sorted, unique."""
    if isinstance(paths_or_glob, (str, os.PathLike)):
        items = [paths_or_glob]
    else:
        items = list(paths_or_glob)
    paths = []
    for item in items:
        item = os.fspath(item)
        if any(ch in item for ch in "*?["):
            found = sorted(glob.glob(item))
            if not found:
                raise FileNotFoundError(f"{item}: no {what} files match this pattern")
            paths.extend(found)
        elif os.path.isdir(item):
            raise ValueError(f"{item}: is a directory; give a glob pattern of {what} files, "
                             f"e.g. {os.path.join(item, '*')!r}")
        elif not os.path.exists(item):
            raise FileNotFoundError(f"{item}: no such {what} file")
        else:
            paths.append(item)
    seen = {}
    for path in paths:
        seen.setdefault(os.path.abspath(path), path)
    if not seen:
        raise FileNotFoundError(f"no {what} files given")
    return list(seen.values())


def _report(problems, allow_partial, what):
    """Raise (or, with allow_partial, warn about) missing or unreadable outputs."""
    if not problems:
        return
    message = f"{what} is incomplete:\n  - " + "\n  - ".join(problems)
    if not allow_partial:
        raise IncompleteOutputError(
            message + "\n(allow_partial=True reads the frames that are there)")
    warnings.warn(message + "\n(reading the frames that are there)", stacklevel=3)


def _lazy_frames(read, paths_per_frame, n_particle, dimension, token):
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


def _kind_codes():
    return {name: getattr(schema, f"KIND_{name.upper()}") for name in schema.KIND_NAMES}


# -- PySPH ------------------------------------------------------------------------------------

#: PySPH kernel class -> flowstruct kernel, where they are the same function of q = r/h
#: with support 2h (checked against PySPH's own values in tests/test_readers.py).
#: PySPH's QuinticSpline, Gaussian, SuperGaussian (support 3h), WendlandQuinticC4 and
#: WendlandQuinticC6 have no equivalent here: such output is refused unless ``kernel=``
#: names one of ours explicitly (an approximation the user then chooses).
PYSPH_KERNELS = {"WendlandQuintic": "wendland_c2", "CubicSpline": "cubic_spline"}

#: PySPH's default kernel when a scheme is configured with none (pysph.sph.scheme).
PYSPH_DEFAULT_KERNEL = "CubicSpline"

_PYSPH_NAME = re.compile(r"^(?P<stem>.*)_(?P<count>\d+)\.(?P<ext>hdf5|npz)$")
_BOUNDARY_WORDS = ("boundary", "solid", "wall", "obstacle", "tank", "bound")


def _pysph_kind(name, kinds):
    codes = _kind_codes()
    if kinds is not None and name in kinds:
        value = kinds[name]
        if isinstance(value, str):
            if value not in codes:
                raise ValueError(f"kinds[{name!r}] = {value!r}: expected one of "
                                 f"{list(codes)} or the codes {schema.KIND_VALUES}")
            return codes[value]
        if int(value) not in schema.KIND_VALUES:
            raise ValueError(f"kinds[{name!r}] = {value!r}: expected one of {schema.KIND_VALUES}")
        return int(value)
    lower = name.lower()
    if "fluid" in lower:
        return schema.KIND_FLUID
    if any(word in lower for word in _BOUNDARY_WORDS):
        return schema.KIND_BOUNDARY
    return None


def _pysph_meta_hdf5(path):
    """(time, {array: number of particles}) from an HDF5 file's header, no particle data."""
    import h5py

    with h5py.File(path, "r") as f:
        if "solver_data" not in f or "particles" not in f:
            raise HistoryFormatError(
                f"{path}: not a PySPH output file (expected the groups 'solver_data' and "
                f"'particles', found {sorted(f.keys())})")
        attrs = f["solver_data"].attrs
        if "t" not in attrs:
            raise HistoryFormatError(f"{path}: solver_data has no time attribute 't'")
        sizes = {}
        for name, group in f["particles"].items():
            if "arrays" not in group or "x" not in group["arrays"]:
                raise HistoryFormatError(f"{path}: particle array {name!r} has no 'arrays/x'")
            sizes[name] = int(group["arrays"]["x"].shape[0])
        return float(attrs["t"]), sizes


def _pysph_npz(path):
    try:
        data = np.load(path, allow_pickle=True)  # PySPH pickles its dicts into the npz
    except Exception as error:
        raise HistoryFormatError(f"{path}: cannot be read as a PySPH .npz file: {error}") \
            from error
    with data:
        if "version" not in data.files or int(data["version"]) != 2:
            raise HistoryFormatError(
                f"{path}: not a PySPH version-2 .npz output file "
                f"(keys {data.files}; version-2 files have 'version', 'particles', "
                "'solver_data')")
        return data["solver_data"].item(), data["particles"].item()


def _pysph_meta_npz(path):
    try:
        with np.load(path, allow_pickle=True) as data:
            if "solver_data" not in data.files:
                raise HistoryFormatError(f"{path}: no 'solver_data' in this .npz file")
            solver_data = data["solver_data"].item()
    except HistoryFormatError:
        raise
    except Exception as error:
        raise HistoryFormatError(f"{path}: cannot be read as a PySPH .npz file: {error}") \
            from error
    if "t" not in solver_data:
        raise HistoryFormatError(f"{path}: solver_data has no time 't'")
    return float(solver_data["t"]), None


def _pysph_arrays(path):
    """{array name: {property: numpy array}} of the stored properties of one file."""
    if path.endswith(".npz"):
        _, particles = _pysph_npz(path)
        return {name: dict(info["arrays"]) for name, info in particles.items()}
    import h5py

    try:
        with h5py.File(path, "r") as f:
            out = {}
            for name, group in f["particles"].items():
                out[name] = {prop: ds[()] for prop, ds in group["arrays"].items()
                             if ds.attrs.get("stored", True)}
            return out
    except (OSError, KeyError) as error:
        raise HistoryFormatError(f"{path}: cannot read the PySPH particle arrays: {error}") \
            from error


def _pysph_select(path, props, name):
    """The real (tag 0, PySPH's Local) particles of one array."""
    tag = props.get("tag")
    if tag is not None and tag.size and np.any(tag != 0):
        keep = tag == 0
        return {k: (v[keep] if v.shape[:1] == tag.shape else v) for k, v in props.items()}
    return props


def _read_pysph_frame(paths, layout):
    """One frame: (position, velocity, density, pressure) in the layout's particle order."""
    (path,) = paths
    arrays = _pysph_arrays(path)
    dimension = layout["dimension"]
    n_total = layout["n_particle"]
    position = np.empty((n_total, dimension))
    velocity = np.zeros((n_total, dimension))
    density = np.empty(n_total)
    pressure = np.full(n_total, np.nan)
    for name, start, count, moving in layout["arrays"]:
        if name not in arrays:
            raise HistoryFormatError(f"{path}: particle array {name!r} is missing "
                                     f"(it is in {layout['first']})")
        props = _pysph_select(path, arrays[name], name)
        n = props["x"].shape[0]
        if n != count:
            raise HistoryFormatError(
                f"{path}: particle array {name!r} has {n} particles, {layout['first']} has "
                f"{count}; flowstruct needs the same particles in every frame")
        rows = slice(start, start + count)
        order = layout["order"][name]
        for axis, key in enumerate("xyz"[:dimension]):
            position[rows, axis] = np.asarray(props[key], dtype=np.float64)[order]
        if moving:
            for axis, key in enumerate("uvw"[:dimension]):
                if key not in props:
                    raise HistoryFormatError(f"{path}: array {name!r} has no velocity {key!r}")
                velocity[rows, axis] = np.asarray(props[key], dtype=np.float64)[order]
        if "rho" not in props:
            raise HistoryFormatError(f"{path}: array {name!r} has no density 'rho'")
        density[rows] = np.asarray(props["rho"], dtype=np.float64)[order]
        if "p" in props:
            pressure[rows] = np.asarray(props["p"], dtype=np.float64)[order]
    return position, velocity, density, pressure


def _pysph_log(directory, stem):
    """(kernel class, dimension, [(time, iteration), ...]) from PySPH's ``<stem>.log``,
    last run in the file (PySPH appends), or None where there is no log."""
    path = os.path.join(directory, f"{stem}.log")
    if not os.path.exists(path):
        return None
    with open(path, errors="replace") as f:
        text = f.read()
    runs = text.split("|Started as:")
    last = runs[-1]
    kernel = re.findall(r"Using kernel:\s*\n-+\n\s*(\w+)\(dim=(\d)\)", last)
    outputs = [(float(t), int(i)) for t, i in
               re.findall(r"Writing output at time ([-+0-9.eE]+), iteration (\d+)", last)]
    return {
        "path": path,
        "kernel": kernel[-1][0] if kernel else None,
        "dimension": int(kernel[-1][1]) if kernel else None,
        "outputs": outputs,
    }


def open_pysph(paths_or_glob, *, kernel=None, smoothing_length=None, dimension=None,
               kinds=None, allow_partial=False):
    """Open PySPH output files (one per time) as a flowstruct Dataset, lazily.

    Parameters
    ----------
    paths_or_glob : str, path or list of them
        The ``<name>_NNNNN.hdf5`` or ``.npz`` files that ``pysph.solver`` writes (one per
        output time), e.g. ``"dam_break_2d_output/*.hdf5"``. All of one format.
    kernel : str, optional
        flowstruct kernel name. Default: from the run's log ``<name>.log`` beside the
        files (PySPH logs "Using kernel: WendlandQuintic(dim=2)"), mapped by
        :data:`PYSPH_KERNELS`; without a log, PySPH's default (CubicSpline ->
        ``"cubic_spline"``) is assumed, with a warning. A PySPH kernel with no
        equivalent here is refused unless this is given.
    smoothing_length : float, optional
        h [m]. Default: the ``h`` property of the fluid arrays in the first file (it must be
        the same for every fluid particle; PySPH runs with adaptive h need this given).
    dimension : {2, 3}, optional
        Default: from the log, else 2 if every z (and w) is 0 in the first file.
    kinds : dict, optional
        Particle-array name -> "fluid", "boundary", "tracer" (or 0, 1, 2). Default: names
        containing "fluid" are fluid, names containing boundary/solid/wall/obstacle/tank
        are boundary; any other name must be given here.
    allow_partial : bool
        Read a set with missing output times or unreadable files (warning) rather than
        raising :class:`IncompleteOutputError`.

    Returns
    -------
    xarray.Dataset
        As :func:`flowstruct.open_history` (dask-backed, one chunk per frame). Particles
        are the arrays' particles, fluid arrays first, in file order within each array
        (PySPH's ``gid`` where it is set, i.e. in parallel runs). Arrays whose velocity is
        not stored (PySPH's fixed walls) get velocity 0. The ``spacing`` attribute is
        estimated as ``(m / rho)^(1/dimension)`` of the fluid in the first file (PySPH
        does not store dx). Attributes ``pysph_arrays`` and ``pysph_kernel`` record the
        origin.

    Notes
    -----
    ``.npz`` files hold pickled dicts, read with ``allow_pickle=True``: open only files
    you trust.
    """
    paths = _expand(paths_or_glob, "PySPH output")
    entries = []
    for path in paths:
        match = _PYSPH_NAME.match(os.path.basename(path))
        if not match:
            raise HistoryFormatError(
                f"{path}: not named like PySPH output (<name>_<iteration>.hdf5 or .npz)")
        entries.append((int(match["count"]), match["ext"], match["stem"], path))
    exts = {e[1] for e in entries}
    if len(exts) > 1:
        raise HistoryFormatError(f"{paths[0]}: mixed .hdf5 and .npz files; give one format")
    stems = {e[2] for e in entries}
    if len(stems) > 1:
        raise HistoryFormatError(f"{paths[0]}: files of several runs ({sorted(stems)}); "
                                 "give the files of one run")
    entries.sort()
    ext, stem = entries[0][1], entries[0][2]
    directory = os.path.dirname(os.path.abspath(entries[0][3]))
    log = _pysph_log(directory, stem)

    # Headers: every file's time (and, for HDF5, array sizes); unreadable files reported.
    meta_of = _pysph_meta_hdf5 if ext == "hdf5" else _pysph_meta_npz
    problems, frames = [], []
    for count, _, _, path in entries:
        try:
            time, sizes = meta_of(path)
        except HistoryFormatError as error:
            problems.append(str(error))
            continue
        except (OSError, ValueError, KeyError) as error:  # h5py: "truncated file", ...
            problems.append(f"{path}: cannot be read ({type(error).__name__}: {error})")
            continue
        frames.append((count, time, sizes, path))
    if log is not None and log["outputs"]:
        present = {count for count, *_ in frames} | {e[0] for e in entries}
        missing = [(t, i) for t, i in log["outputs"] if i not in present]
        problems.extend(
            f"{os.path.join(directory, f'{stem}_{i:05d}.{ext}')}: missing (the log "
            f"{log['path']} records an output at t = {t:g}, iteration {i})"
            for t, i in missing)
    elif len(frames) >= 3:
        counts = np.array([c for c, *_ in frames])
        steps = np.diff(counts)[:-1]  # the last output is the final time, off the period
        if steps.size and steps.min() > 0 and np.all(steps % steps.min() == 0) \
                and steps.max() > steps.min():
            step = steps.min()
            gaps = [(a, b) for a, b in itertools.pairwise(counts[:-1]) if b - a > step]
            problems.extend(f"{directory}: no output between iterations {a} and {b} "
                            f"(the others are every {step} iterations)" for a, b in gaps)
    _report(problems, allow_partial, f"PySPH output {os.path.join(directory, stem)}_*.{ext}")
    if not frames:
        raise HistoryFormatError(f"{directory}: no readable PySPH output file")
    times = np.array([t for _, t, _, _ in frames])
    if np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise HistoryFormatError(
            f"{frames[k + 1][3]}: time {times[k + 1]:g} does not follow {times[k]:g} of "
            f"{frames[k][3]}; frame times must increase with the iteration number")

    # The structure from the first readable file.
    first = frames[0][3]
    arrays = _pysph_arrays(first)
    first_sizes = {name: props["x"].shape[0] for name, props in arrays.items()}
    for _, _, sizes, path in frames[1:]:
        if sizes is not None and sizes != first_sizes:
            raise HistoryFormatError(
                f"{path}: particle arrays {sizes} differ from {first_sizes} in {first}; "
                "flowstruct needs the same particles in every frame")
    named = []
    unknown = []
    for name in sorted(arrays):
        kind = _pysph_kind(name, kinds)
        if kind is None:
            unknown.append(name)
        named.append((kind, name))
    if unknown:
        raise ValueError(
            f"{first}: cannot tell the kind of particle array(s) {unknown}; pass "
            f"kinds={{{unknown[0]!r}: 'fluid' or 'boundary'}} (arrays: {sorted(arrays)})")
    named.sort()
    if not any(kind == schema.KIND_FLUID for kind, _ in named):
        raise HistoryFormatError(f"{first}: no fluid particle array among {sorted(arrays)} "
                                 "(pass kinds= to say which is fluid)")

    if dimension is None:
        dimension = log["dimension"] if log and log["dimension"] else None
    if dimension is None:
        flat = all(np.all(np.asarray(p.get("z", 0.0)) == 0)
                   and np.all(np.asarray(p.get("w", 0.0)) == 0) for p in arrays.values())
        dimension = 2 if flat else 3
    dimension = int(dimension)
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")

    layout_arrays, order, masses, kind_codes, ids = [], {}, [], [], []
    start = 0
    for kind, name in named:
        props = _pysph_select(first, arrays[name], name)
        n = props["x"].shape[0]
        gid = props.get("gid")
        if gid is not None and gid.size and np.all(gid != np.iinfo(np.uint32).max) \
                and np.unique(gid).size == n:
            order[name] = np.argsort(gid, kind="stable")
        else:
            order[name] = np.arange(n)
        moving = all(key in props for key in "uvw"[:dimension])
        if kind == schema.KIND_FLUID and not moving:
            raise HistoryFormatError(f"{first}: fluid array {name!r} has no stored velocity")
        if "m" not in props:
            raise HistoryFormatError(f"{first}: array {name!r} has no mass 'm'")
        layout_arrays.append((name, start, n, moving))
        masses.append(np.asarray(props["m"], dtype=np.float64)[order[name]])
        kind_codes.append(np.full(n, kind, dtype=np.int8))
        ids.append(start + np.arange(n))
        start += n
    layout = {"arrays": tuple(layout_arrays), "order": order, "n_particle": start,
              "dimension": dimension, "first": first}

    # Kernel and smoothing length.
    pysph_kernel = log["kernel"] if log else None
    if kernel is None:
        if pysph_kernel is None:
            pysph_kernel = PYSPH_DEFAULT_KERNEL
            warnings.warn(
                f"{directory}: no PySPH log {stem}.log naming the kernel; assuming PySPH's "
                f"default {PYSPH_DEFAULT_KERNEL} (pass kernel= to say otherwise)", stacklevel=2)
        if pysph_kernel not in PYSPH_KERNELS:
            raise ValueError(
                f"{log['path'] if log else directory}: PySPH kernel {pysph_kernel} has no "
                f"equivalent in flowstruct (which has {sorted(PYSPH_KERNELS.values())}, "
                f"PySPH's {sorted(PYSPH_KERNELS)}); pass kernel= to analyse with one of ours "
                "anyway")
        kernel = PYSPH_KERNELS[pysph_kernel]
    fluid_h = np.concatenate([np.asarray(arrays[n]["h"], dtype=np.float64)
                              for k, n in named if k == schema.KIND_FLUID and "h" in arrays[n]]
                             or [np.array([])])
    if smoothing_length is None:
        if fluid_h.size == 0:
            raise HistoryFormatError(f"{first}: no smoothing length 'h' stored; pass "
                                     "smoothing_length=")
        if not np.allclose(fluid_h, fluid_h[0], rtol=1e-6, atol=0):
            raise HistoryFormatError(
                f"{first}: the fluid's h varies ({fluid_h.min():g} to {fluid_h.max():g} m; "
                "an adaptive-h run); flowstruct uses one h: pass smoothing_length=")
        smoothing_length = float(fluid_h[0])

    volume = np.concatenate([
        np.asarray(_pysph_select(first, arrays[n], n)["m"], dtype=np.float64)
        / np.asarray(_pysph_select(first, arrays[n], n)["rho"], dtype=np.float64)
        for k, n in named if k == schema.KIND_FLUID])
    spacing = float(np.median(volume) ** (1.0 / dimension))

    token = dask.base.tokenize("pysph", [p for *_, p in frames],
                               [os.path.getmtime(p) for *_, p in frames], dimension)
    position, velocity, density, pressure = _lazy_frames(
        _read_pysph_frame_task, [((p,), layout) for *_, p in frames], start, dimension,
        f"open_pysph-{token}")
    attrs = {
        "title": f"PySPH output {stem}",
        "source": f"PySPH output files {os.path.join(directory, stem)}_*.{ext}, read by "
                  "flowstruct.open_pysph",
        "kernel": kernel,
        "dimension": dimension,
        "smoothing_length": float(smoothing_length),
        "spacing": spacing,
        "spacing_note": "estimated as (m/rho)^(1/dimension) of the fluid in the first file",
        "precision": "float64",
        "pysph_arrays": " ".join(f"{n}:{schema.KIND_NAMES[k]}" for k, n in named),
        "pysph_kernel": pysph_kernel or "",
    }
    info = os.path.join(directory, f"{stem}.info")
    if os.path.exists(info):
        try:
            with open(info) as f:
                details = json.load(f)
            attrs["pysph_args"] = " ".join(map(str, details.get("args", [])))
            if details.get("completed") is False:
                warnings.warn(f"{info}: the PySPH run did not complete", stacklevel=2)
        except (OSError, ValueError):
            pass
    return _assemble(
        time=times, particle=np.concatenate(ids), position=position, velocity=velocity,
        density=density, pressure=pressure, mass=np.concatenate(masses),
        kind=np.concatenate(kind_codes),
        parent=None, dimension=dimension, attrs=attrs)


def _read_pysph_frame_task(args):
    """The per-frame task (kept separate so tests can count the reads)."""
    paths, layout = args
    return _read_pysph_frame(paths, layout)


# -- DualSPHysics -------------------------------------------------------------------------------

_DSPH_NAME = re.compile(r"^(?P<set>.*?)_?(?P<part>\d+)\.(?P<ext>vtk|csv)$", re.IGNORECASE)

#: DualSPHysics particle Type (src/source/JParticlesDef.h): 0 fixed, 1 moving, 2 floating
#: boundary, 3 fluid.
DSPH_TYPE_FLUID = 3

_DSPH_KERNELS = {"wendland": "wendland_c2", "wendland_c2": "wendland_c2",
                 "cubic": "cubic_spline", "cubic_spline": "cubic_spline"}

_VTK_TYPES = {"float": ">f4", "double": ">f8", "int": ">i4", "unsigned_int": ">u4",
              "short": ">i2", "unsigned_short": ">u2", "char": ">i1", "unsigned_char": ">u1",
              "long": ">i8", "unsigned_long": ">u8", "vtkidtype": ">i8"}


def read_legacy_vtk(path):
    """Points and point data of a legacy binary VTK file (as DualSPHysics' PartVTK writes).

    meshio (5.3) does not read legacy ``POLYDATA``, which is what PartVTK writes
    (``JSpVtkData::SaveVtk``), so this small parser does: ``BINARY`` (big-endian) data,
    ``POINTS``, cell sections (skipped), ``POINT_DATA`` with ``SCALARS``, ``VECTORS`` and
    ``FIELD`` arrays.

    Returns
    -------
    points : ndarray (n, 3) float64
    point_data : dict name -> ndarray (n,) or (n, components)
    """
    with open(path, "rb") as f:
        data = f.read()
    cursor = 0

    def line():
        nonlocal cursor
        while True:
            end = data.find(b"\n", cursor)
            if end < 0:
                if cursor >= len(data):
                    return None
                end = len(data)
            text = data[cursor:end].decode("latin-1").strip()
            cursor = end + 1
            if text:
                return text

    def block(count, vtk_type, what):
        nonlocal cursor
        dtype = np.dtype(_VTK_TYPES.get(vtk_type.lower(), "") or "V1")
        if vtk_type.lower() not in _VTK_TYPES:
            raise HistoryFormatError(f"{path}: unsupported VTK data type {vtk_type!r} in {what}")
        size = count * dtype.itemsize
        if cursor + size > len(data):
            raise HistoryFormatError(
                f"{path}: truncated: {what} needs {size} bytes at byte {cursor}, the file ends "
                f"at {len(data)}")
        values = np.frombuffer(data, dtype=dtype, count=count, offset=cursor)
        cursor += size
        return values.astype(np.float64 if dtype.kind == "f" else np.int64)

    header = line()
    if header is None or not header.lower().startswith("# vtk datafile"):
        raise HistoryFormatError(f"{path}: not a legacy VTK file (first line {header!r})")
    line()  # title
    encoding = (line() or "").upper()
    if encoding != "BINARY":
        raise HistoryFormatError(f"{path}: {encoding or 'no'} encoding; only BINARY legacy "
                                 "VTK (as PartVTK writes) is read")
    dataset = line() or ""
    if not dataset.upper().startswith("DATASET"):
        raise HistoryFormatError(f"{path}: expected a DATASET line, got {dataset!r}")
    points, point_data, n_points = None, {}, None
    while True:
        text = line()
        if text is None:
            break
        words = text.split()
        key = words[0].upper()
        if key == "POINTS":
            n_points = int(words[1])
            points = block(3 * n_points, words[2], "POINTS").reshape(n_points, 3)
        elif key in ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS", "CELLS"):
            block(int(words[2]), "int", key)
        elif key == "CELL_TYPES":
            block(int(words[1]), "int", key)
        elif key == "POINT_DATA":
            if n_points is not None and int(words[1]) != n_points:
                raise HistoryFormatError(f"{path}: POINT_DATA {words[1]} != POINTS {n_points}")
        elif key == "SCALARS":
            components = int(words[3]) if len(words) > 3 else 1
            following = cursor
            peek = line()
            if peek is None or not peek.upper().startswith("LOOKUP_TABLE"):
                cursor = following
            values = block(n_points * components, words[2], f"SCALARS {words[1]}")
            point_data[words[1]] = values.reshape(n_points, components).squeeze(axis=1) \
                if components == 1 else values.reshape(n_points, components)
        elif key in ("VECTORS", "NORMALS"):
            point_data[words[1]] = block(3 * n_points, words[2], f"{key} {words[1]}").reshape(
                n_points, 3)
        elif key == "FIELD":
            for _ in range(int(words[2])):
                spec = line()
                if spec is None:
                    raise HistoryFormatError(f"{path}: truncated in FIELD {words[1]}")
                name, components, count, vtk_type = spec.split()[:4]
                values = block(int(components) * int(count), vtk_type, f"field {name}")
                point_data[name] = values if int(components) == 1 else values.reshape(
                    int(count), int(components))
        elif key in ("CELL_DATA", "METADATA", "INFORMATION", "NAME"):
            break  # nothing flowstruct needs follows
        else:
            raise HistoryFormatError(f"{path}: unexpected VTK section {text[:40]!r}")
    if points is None:
        raise HistoryFormatError(f"{path}: no POINTS section")
    return points, point_data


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


def open_dualsphysics(paths_or_glob, *, kernel, spacing, smoothing_length=None, coefh=None,
                      time_out=None, times=None, rho0=None, dimension=None,
                      allow_partial=False):
    """Open DualSPHysics particle files exported by PartVTK as a flowstruct Dataset, lazily.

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
        DualSPHysics' names "Wendland" / "Cubic".
    spacing : float
        The run's particle spacing dp [m].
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
    paths = _expand(paths_or_glob, "DualSPHysics")
    kernel_name = _DSPH_KERNELS.get(str(kernel).lower())
    if kernel_name is None:
        raise ValueError(f"kernel={kernel!r}: expected one of {sorted(set(_DSPH_KERNELS))}")
    spacing = float(spacing)
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing}")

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
    _report(problems, allow_partial, f"DualSPHysics output ({', '.join(sorted(sets))})")
    bad = {p for p in paths if os.path.getsize(p) == 0}
    parts = [p for p in parts if all(p in files and files[p] not in bad
                                     for files in sets.values())]
    if not parts:
        raise HistoryFormatError(f"{paths[0]}: no part has every set's file")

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

    first_paths = [files[parts[0]] for _, files in sorted(sets.items())]
    first = [_read_dsph_file(p) for p in first_paths]
    idp = np.concatenate([f["idp"].astype(np.int64) for f in first])
    if np.unique(idp).size != idp.size:
        raise HistoryFormatError(f"{first_paths}: particle ids (Idp) repeat across the files "
                                 "of part {parts[0]} (the same particles in two sets?)")
    order = np.argsort(idp)
    ids = idp[order]
    types = np.concatenate([f["type"] for f in first]).astype(np.int64)[order]
    if np.any((types < 0) | (types > DSPH_TYPE_FLUID)):
        raise HistoryFormatError(f"{first_paths}: Type outside 0-3 (fixed, moving, floating, "
                                 "fluid; JParticlesDef.h)")
    kind = np.where(types == DSPH_TYPE_FLUID, schema.KIND_FLUID, schema.KIND_BOUNDARY).astype(
        np.int8)
    pos = np.concatenate([f["pos"] for f in first])
    if dimension is None:
        dimension = 2 if np.ptp(pos[:, 1]) == 0 else 3
    dimension = int(dimension)
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    axes = [0, 2] if dimension == 2 else [0, 1, 2]
    if "mass" in first[0]:
        mass = np.concatenate([f["mass"] for f in first])[order]
    elif rho0 is not None:
        mass = np.full(ids.size, float(rho0) * spacing**dimension)
    else:
        raise ValueError(f"{first_paths[0]}: no Mass in the files: give rho0= (masses are "
                         "rho0 dp^dimension) or export with -vars:+mass")
    if smoothing_length is None:
        if coefh is None:
            raise ValueError("give smoothing_length= (h [m]) or coefh= (DualSPHysics' "
                             "CoefH, h = coefh sqrt(dimension) dp)")
        smoothing_length = float(coefh) * math.sqrt(dimension * spacing**2)
    layout = {"ids": ids, "dimension": dimension, "axes": axes, "first": first_paths[0]}
    frame_paths = [tuple(files[p] for _, files in sorted(sets.items())) for p in parts]
    token = dask.base.tokenize("dualsphysics", frame_paths,
                               [os.path.getmtime(p) for ps in frame_paths for p in ps], axes)
    position, velocity, density, pressure = _lazy_frames(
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
    return _assemble(
        time=times, particle=ids, position=position, velocity=velocity, density=density,
        pressure=pressure, mass=mass, kind=kind, parent=None, dimension=dimension,
        attrs=attrs)
