"""PySPH output (``<name>_NNNNN.hdf5`` or ``.npz``, one file per output time) as a Dataset.

:func:`open_pysph` returns the Dataset of :func:`flowstruct.open_history`
(``data_schema.md``, "Other codes' output"), lazily: at opening only the first readable
file is read (arrays, masses, kinds, h), plus every file's header (its time and, for HDF5,
its array sizes; no particle data); every frame is then one :func:`dask.delayed` read of
its file. A set with a missing output time or an unreadable file raises
:class:`~flowstruct.io.readers.IncompleteOutputError` unless ``allow_partial=True``.

``.npz`` files are PySPH's pickled dicts: they are read without unpickling arbitrary
objects (:mod:`flowstruct.io.readers._npz`) unless ``allow_pickle=True`` is passed.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import warnings

import dask
import numpy as np

from solver.core import schema

from ..dataset import assemble
from ..errors import HistoryFormatError
from ._common import check_dimension, expand_paths, kind_codes, lazy_frames, report_incomplete
from ._npz import PickleRefused, load_member
from .pysph_domain import domain_attributes
from ...api import public

__all__ = ["PYSPH_DEFAULT_KERNEL", "PYSPH_KERNELS", "PickleRequiredError", "open_pysph"]

#: PySPH kernel class -> flowstruct kernel: every kernel PySPH 1.0b2 ships for 2D and 3D,
#: each the same function of q = r/h with the same h, support (PySPH's radius_scale: 2 h,
#: or 3 h for QuinticSpline, Gaussian, SuperGaussian) and normalisation (checked against
#: PySPH's own values and gradients in tests/solver_tests/test_kernels.py). Its 1D-only
#: kernels (WendlandQuinticC2_1D, ...) have no equivalent: such output is refused unless
#: ``kernel=`` names one of ours.
PYSPH_KERNELS = {"WendlandQuintic": "wendland_c2", "CubicSpline": "cubic_spline",
                 "WendlandQuinticC4": "wendland_c4", "WendlandQuinticC6": "wendland_c6",
                 "QuinticSpline": "quintic_spline", "Gaussian": "gaussian",
                 "SuperGaussian": "super_gaussian"}

#: PySPH's default kernel when a scheme is configured with none (pysph.sph.scheme).
PYSPH_DEFAULT_KERNEL = "CubicSpline"

_PYSPH_NAME = re.compile(r"^(?P<stem>.*)_(?P<count>\d+)\.(?P<ext>hdf5|npz)$")
_BOUNDARY_WORDS = ("boundary", "solid", "wall", "obstacle", "tank", "bound")


class PickleRequiredError(HistoryFormatError):
    """A PySPH ``.npz`` file that only full unpickling (``allow_pickle=True``) can read."""


# -- one file -----------------------------------------------------------------------------


def _pysph_kind(name, kinds):
    """The kind code of a particle array: from ``kinds``, else from its name, else None."""
    codes = kind_codes()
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



def _npz_dict(path, name, allow_pickle):
    """The dict that PySPH pickled as the 0-d object array ``name`` of an ``.npz`` file."""
    try:
        value = load_member(path, name, allow_pickle=allow_pickle)
    except PickleRefused as error:
        raise PickleRequiredError(
            f"{path}: the {name!r} member cannot be read without full unpickling ({error}); "
            "unpickling can run arbitrary code: pass allow_pickle=True to open_pysph only "
            "for files you trust") from error
    except KeyError:
        raise HistoryFormatError(f"{path}: no {name!r} in this .npz file") from None
    except Exception as error:  # zipfile.BadZipFile, OSError, ValueError (numpy), EOFError
        raise HistoryFormatError(f"{path}: cannot be read as a PySPH .npz file: {error}") \
            from error
    value = value.item() if value.shape == () else None
    if not isinstance(value, dict):
        raise HistoryFormatError(f"{path}: {name!r} is not the dict PySPH writes")
    return value


def _pysph_npz(path, allow_pickle):
    """(solver_data, particles) of a PySPH version-2 ``.npz`` file."""
    try:
        with np.load(path, allow_pickle=False) as data:  # listing and the version: no pickle
            keys = data.files
            version = int(data["version"]) if "version" in keys else None
    except Exception as error:
        raise HistoryFormatError(f"{path}: cannot be read as a PySPH .npz file: {error}") \
            from error
    if version != 2:
        raise HistoryFormatError(
            f"{path}: not a PySPH version-2 .npz output file "
            f"(keys {keys}; version-2 files have 'version', 'particles', 'solver_data')")
    return _npz_dict(path, "solver_data", allow_pickle), _npz_dict(path, "particles",
                                                                    allow_pickle)


def _pysph_meta_npz(path, allow_pickle):
    """(time, None) from an ``.npz`` file's solver_data (its sizes need the particles)."""
    solver_data = _npz_dict(path, "solver_data", allow_pickle)
    if "t" not in solver_data:
        raise HistoryFormatError(f"{path}: solver_data has no time 't'")
    return float(solver_data["t"]), None


def _pysph_arrays(path, allow_pickle=False):
    """{array name: {property: numpy array}} of the stored properties of one file."""
    if path.endswith(".npz"):
        _, particles = _pysph_npz(path, allow_pickle)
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


def _pysph_select(props):
    """The real (tag 0, PySPH's Local) particles of one array."""
    tag = props.get("tag")
    if tag is not None and tag.size and np.any(tag != 0):
        keep = tag == 0
        return {k: (v[keep] if v.shape[:1] == tag.shape else v) for k, v in props.items()}
    return props


def _read_pysph_frame(paths, layout):
    """One frame: (position, velocity, density, pressure) in the layout's particle order."""
    (path,) = paths
    arrays = _pysph_arrays(path, layout["allow_pickle"])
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
        props = _pysph_select(arrays[name])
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


def _read_pysph_frame_task(args):
    """The per-frame task (kept separate so tests can count the reads)."""
    paths, layout = args
    return _read_pysph_frame(paths, layout)


def _pysph_log(directory, stem):
    """(kernel class, dimension, [(time, iteration), ...], gravity) from PySPH's
    ``<stem>.log``, last run in the file (PySPH appends), or None where there is no log.
    The gravity is the ``gx, gy, gz`` of the equations the log prints (the momentum
    equation's), None where it names none."""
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
    gravity = re.findall(r"gx=([-+0-9.eE]+),\s*gy=([-+0-9.eE]+),\s*gz=([-+0-9.eE]+)", last)
    return {
        "path": path,
        "kernel": kernel[-1][0] if kernel else None,
        "dimension": int(kernel[-1][1]) if kernel else None,
        "outputs": outputs,
        "gravity": tuple(float(g) for g in gravity[-1]) if gravity else None,
    }



# -- the run ----------------------------------------------------------------------------


@public
def open_pysph(paths_or_glob, *, kernel=None, smoothing_length=None, dimension=None,
               kinds=None, allow_partial=False, allow_pickle=False, domain=None):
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
    allow_pickle : bool, default False
        ``.npz`` files only: unpickle them with numpy (``np.load(allow_pickle=True)``),
        which can run arbitrary code from the file: only for files you trust. Not needed
        for what PySPH writes (see Notes).
    domain : dict or pysph.base.nnps.DomainManager, optional
        The run's periodic box, which PySPH's files do not record: the keywords of the
        ``DomainManager`` its ``create_domain()`` returns, e.g. for PySPH's Taylor-Green
        example ``dict(xmin=0, xmax=1, ymin=0, ymax=1, periodic_in_x=True,
        periodic_in_y=True)``, or that ``DomainManager``. It sets the attributes
        ``periodic``, ``domain_lower`` and ``domain_upper`` (a non-periodic axis without
        bounds: the first file's particle extent), so that the VGT and every separation
        wrap around the period (:mod:`flowstruct.io.readers.pysph_domain`). Default: none, no
        axis periodic, no domain attributes.

    Returns
    -------
    xarray.Dataset
        As :func:`flowstruct.open_history` (dask-backed, one chunk per frame). Particles
        are the arrays' particles, fluid arrays first, in file order within each array
        (PySPH's ``gid`` where it is set, i.e. in parallel runs). Arrays whose velocity is
        not stored (PySPH's fixed walls) get velocity 0. The ``spacing`` attribute is
        estimated as ``(m / rho)^(1/dimension)`` of the fluid in the first file (PySPH
        does not store dx). Attributes ``pysph_arrays`` and ``pysph_kernel`` record the
        origin. ``dimension`` is 2 for a 2D PySPH run (whose files store a z column of
        zeros), with no z component.

    Raises
    ------
    PickleRequiredError
        An ``.npz`` file whose pickles name anything but dicts, lists, strings, numbers
        and numpy arrays, dtypes and scalars, without ``allow_pickle=True``.

    Notes
    -----
    PySPH's ``.npz`` files store their particle arrays and solver data as pickled dicts
    (0-d object arrays). Without ``allow_pickle``, those are read by a restricted
    unpickler that builds only dicts, lists, tuples, strings, numbers and numpy arrays,
    dtypes and scalars and calls nothing else (:mod:`flowstruct.io.readers._npz`): every
    property PySPH stores is read, nothing is lost.
    """
    run = _pysph_run(expand_paths(paths_or_glob, "PySPH output"))
    directory, stem, ext = run["directory"], run["stem"], run["ext"]
    frames, problems = _pysph_headers(run["entries"], ext, allow_pickle)
    problems += _missing_outputs(run, frames)
    report_incomplete(problems, allow_partial,
                      f"PySPH output {os.path.join(directory, stem)}_*.{ext}")
    if not frames:
        raise HistoryFormatError(f"{directory}: no readable PySPH output file")
    times = _frame_times(frames)

    # The structure from the first readable file.
    first = frames[0][3]
    arrays = _pysph_arrays(first, allow_pickle)
    _check_same_arrays(first, arrays, frames)
    named = _named_arrays(first, arrays, kinds)
    if dimension is None and run["log"]:
        dimension = run["log"]["dimension"] or None
    dimension = _dimension(dimension, arrays)
    layout, particles = _layout(first, arrays, named, dimension)
    layout["allow_pickle"] = bool(allow_pickle)

    kernel, pysph_kernel = _kernel(kernel, run)
    if smoothing_length is None:
        smoothing_length = _fluid_smoothing_length(first, arrays, named)
    volume = np.concatenate([
        np.asarray(_pysph_select(arrays[n])["m"], dtype=np.float64)
        / np.asarray(_pysph_select(arrays[n])["rho"], dtype=np.float64)
        for k, n in named if k == schema.KIND_FLUID])
    spacing = float(np.median(volume) ** (1.0 / dimension))

    token = dask.base.tokenize("pysph", [p for *_, p in frames],
                               [os.path.getmtime(p) for *_, p in frames], dimension,
                               bool(allow_pickle))
    position, velocity, density, pressure = lazy_frames(
        _read_pysph_frame_task, [((p,), layout) for *_, p in frames], layout["n_particle"],
        dimension, f"open_pysph-{token}")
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
    attrs.update(_run_info(directory, stem))
    gravity = run["log"] and run["log"]["gravity"]
    if gravity and any(gravity):  # the figures' side view (flowstruct.plot.style.view_plane)
        attrs["gravity"] = np.asarray(gravity[:dimension], dtype=np.float64)
    if domain is not None:
        attrs.update(_domain(domain, dimension, arrays, named))
    return assemble(
        time=times, particle=particles["ids"], position=position, velocity=velocity,
        density=density, pressure=pressure, mass=particles["mass"], kind=particles["kind"],
        parent=None, dimension=dimension, attrs=attrs)


def _pysph_run(paths):
    """The files of one run: entries (count, ext, stem, path) by iteration, its stem,
    format, directory and log (:func:`_pysph_log`)."""
    entries = []
    for path in paths:
        match = _PYSPH_NAME.match(os.path.basename(path))
        if not match:
            raise HistoryFormatError(
                f"{path}: not named like PySPH output (<name>_<iteration>.hdf5 or .npz)")
        entries.append((int(match["count"]), match["ext"], match["stem"], path))
    if len({e[1] for e in entries}) > 1:
        raise HistoryFormatError(f"{paths[0]}: mixed .hdf5 and .npz files; give one format")
    stems = {e[2] for e in entries}
    if len(stems) > 1:
        raise HistoryFormatError(f"{paths[0]}: files of several runs ({sorted(stems)}); "
                                 "give the files of one run")
    entries.sort()
    ext, stem = entries[0][1], entries[0][2]
    directory = os.path.dirname(os.path.abspath(entries[0][3]))
    return {"entries": entries, "ext": ext, "stem": stem, "directory": directory,
            "log": _pysph_log(directory, stem)}


def _pysph_headers(entries, ext, allow_pickle):
    """Frames (count, time, sizes or None, path) of the readable files, and the problems
    (one line per unreadable file)."""
    problems, frames = [], []
    for count, _, _, path in entries:
        try:
            if ext == "hdf5":
                time, sizes = _pysph_meta_hdf5(path)
            else:
                time, sizes = _pysph_meta_npz(path, allow_pickle)
        except PickleRequiredError:
            raise  # not a damaged file: the caller must decide to trust it
        except HistoryFormatError as error:
            problems.append(str(error))
            continue
        except (OSError, ValueError, KeyError) as error:  # h5py: "truncated file", ...
            problems.append(f"{path}: cannot be read ({type(error).__name__}: {error})")
            continue
        frames.append((count, time, sizes, path))
    return frames, problems


def _missing_outputs(run, frames):
    """Output times missing from the set: those the log records, else gaps in the
    iteration numbers of a regular output period."""
    directory, stem, ext, log = run["directory"], run["stem"], run["ext"], run["log"]
    if log is not None and log["outputs"]:
        present = {count for count, *_ in frames} | {e[0] for e in run["entries"]}
        return [f"{os.path.join(directory, f'{stem}_{i:05d}.{ext}')}: missing (the log "
                f"{log['path']} records an output at t = {t:g}, iteration {i})"
                for t, i in log["outputs"] if i not in present]
    if len(frames) < 3:
        return []
    counts = np.array([c for c, *_ in frames])
    steps = np.diff(counts)[:-1]  # the last output is the final time, off the period
    if not (steps.size and steps.min() > 0 and np.all(steps % steps.min() == 0)
            and steps.max() > steps.min()):
        return []
    step = steps.min()
    gaps = [(a, b) for a, b in itertools.pairwise(counts[:-1]) if b - a > step]
    return [f"{directory}: no output between iterations {a} and {b} "
            f"(the others are every {step} iterations)" for a, b in gaps]


def _frame_times(frames):
    """The frames' times, checked to increase with the iteration number."""
    times = np.array([t for _, t, _, _ in frames])
    if np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise HistoryFormatError(
            f"{frames[k + 1][3]}: time {times[k + 1]:g} does not follow {times[k]:g} of "
            f"{frames[k][3]}; frame times must increase with the iteration number")
    return times


def _check_same_arrays(first, arrays, frames):
    """Every frame whose header gives array sizes has the first file's sizes."""
    first_sizes = {name: props["x"].shape[0] for name, props in arrays.items()}
    for _, _, sizes, path in frames[1:]:
        if sizes is not None and sizes != first_sizes:
            raise HistoryFormatError(
                f"{path}: particle arrays {sizes} differ from {first_sizes} in {first}; "
                "flowstruct needs the same particles in every frame")


def _named_arrays(first, arrays, kinds):
    """[(kind, array name)] sorted, fluid first; every array's kind known, one fluid."""
    named, unknown = [], []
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
    return named


def _dimension(dimension, arrays):
    """``dimension`` as given (or logged), else 2 where every z and w is 0."""
    if dimension is None:
        flat = all(np.all(np.asarray(p.get("z", 0.0)) == 0)
                   and np.all(np.asarray(p.get("w", 0.0)) == 0) for p in arrays.values())
        dimension = 2 if flat else 3
    return check_dimension(dimension)


def _layout(first, arrays, named, dimension):
    """The frame layout (arrays' rows, particle order) and the per-particle ids, masses
    and kinds, from the first file."""
    layout_arrays, order, masses, kind_codes_, ids = [], {}, [], [], []
    start = 0
    for kind, name in named:
        props = _pysph_select(arrays[name])
        n = props["x"].shape[0]
        gid = props.get("gid")
        # PySPH's global ids, where a parallel run set them (unset: the uint32 maximum).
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
        if "rho" not in props:  # every frame reads it; the spacing is estimated from it
            raise HistoryFormatError(f"{first}: array {name!r} has no density 'rho'")
        layout_arrays.append((name, start, n, moving))
        masses.append(np.asarray(props["m"], dtype=np.float64)[order[name]])
        kind_codes_.append(np.full(n, kind, dtype=np.int8))
        ids.append(start + np.arange(n))
        start += n
    layout = {"arrays": tuple(layout_arrays), "order": order, "n_particle": start,
              "dimension": dimension, "first": first}
    particles = {"ids": np.concatenate(ids), "mass": np.concatenate(masses),
                 "kind": np.concatenate(kind_codes_)}
    return layout, particles


def _kernel(kernel, run):
    """(flowstruct kernel, PySPH kernel class or None): ``kernel`` if given, else the
    logged (or PySPH's default) kernel class mapped by :data:`PYSPH_KERNELS`."""
    log, directory = run["log"], run["directory"]
    pysph_kernel = log["kernel"] if log else None
    if kernel is not None:
        return kernel, pysph_kernel
    if pysph_kernel is None:
        pysph_kernel = PYSPH_DEFAULT_KERNEL
        warnings.warn(
            f"{directory}: no PySPH log {run['stem']}.log naming the kernel; assuming "
            f"PySPH's default {PYSPH_DEFAULT_KERNEL} (pass kernel= to say otherwise)",
            stacklevel=3)
    if pysph_kernel not in PYSPH_KERNELS:
        raise ValueError(
            f"{log['path'] if log else directory}: PySPH kernel {pysph_kernel} has no "
            f"equivalent in flowstruct (which has {sorted(PYSPH_KERNELS.values())}, "
            f"PySPH's {sorted(PYSPH_KERNELS)}); pass kernel= to analyse with one of ours "
            "anyway")
    return PYSPH_KERNELS[pysph_kernel], pysph_kernel


def _domain(domain, dimension, arrays, named):
    """The domain attributes of ``domain=`` (:func:`domain_attributes`), with the first
    file's particle extent for the axes it leaves unbounded."""
    columns = [np.concatenate([np.asarray(_pysph_select(arrays[n])[key], dtype=np.float64)
                               for _, n in named]) for key in "xyz"[:dimension]]
    lower = [float(c.min()) for c in columns]
    upper = [float(c.max()) for c in columns]
    return domain_attributes(domain, dimension, lower, upper)


def _fluid_smoothing_length(first, arrays, named):
    """The one h of every fluid particle of the first file (flowstruct uses one h)."""
    fluid_h = np.concatenate([np.asarray(arrays[n]["h"], dtype=np.float64)
                              for k, n in named if k == schema.KIND_FLUID and "h" in arrays[n]]
                             or [np.array([])])
    if fluid_h.size == 0:
        raise HistoryFormatError(f"{first}: no smoothing length 'h' stored; pass "
                                 "smoothing_length=")
    if not np.allclose(fluid_h, fluid_h[0], rtol=1e-6, atol=0):
        raise HistoryFormatError(
            f"{first}: the fluid's h varies ({fluid_h.min():g} to {fluid_h.max():g} m; "
            "an adaptive-h run); flowstruct uses one h: pass smoothing_length=")
    return float(fluid_h[0])


def _run_info(directory, stem):
    """``pysph_args`` from PySPH's ``<stem>.info`` (warning if the run did not complete)."""
    info = os.path.join(directory, f"{stem}.info")
    if not os.path.exists(info):
        return {}
    try:
        with open(info) as f:
            details = json.load(f)
    except (OSError, ValueError):
        return {}
    if details.get("completed") is False:
        warnings.warn(f"{info}: the PySPH run did not complete", stacklevel=3)
    return {"pysph_args": " ".join(map(str, details.get("args", [])))}
