"""The solver's netCDF history read into the presented Dataset, with the checks that
:func:`flowstruct.open_history` documents (:mod:`flowstruct.io.checks`; the layouts:
:mod:`flowstruct.io.history_layout`).
"""

import os
import warnings

import numpy as np
import xarray as xr

from solver.core import layout, schema
from solver.core.netcdf_lock import NETCDF_LOCK
from solver.core.output_guard import busy_error

from . import checks, history_layout
from .dataset import assemble
from .errors import HistoryFormatError


def open_netcdf_history(path, chunks):
    """:func:`open_history` of a netCDF history (the solver's; the checks above)."""
    path = os.fspath(path)
    checks.check_input_file(path)  # a FIFO, a device, a folder: refused unopened
    disk_chunks = _disk_chunks(chunks)
    raw = _open_raw(path, eager=chunks is None)
    try:
        # Either layout, legacy or current, as the current one with static values filled
        # in (flowstruct.io.history_layout; data_schema.md, *Layouts*).
        raw = history_layout.normalise(raw, path)
        dimension, has_parent, has_energy = _check_schema(raw, path)
        ds = _present(raw, dimension, has_parent, path, disk_chunks, has_energy)
    except BaseException:
        raw.close()
        raise
    if chunks is None:
        raw.close()  # everything is in memory
    else:
        ds.set_close(raw.close)  # dask still reads from the file
    ds.encoding["source"] = os.path.abspath(path)  # as xarray's; writers refuse to go over it
    return ds


def _open_raw(path, eager):
    """The file as a raw Dataset, backed lazily by the file; its sizes checked against
    the file's before xarray reads anything (it loads dimension coordinates)."""
    import netCDF4

    try:
        with NETCDF_LOCK, netCDF4.Dataset(path) as nc:
            checks.check_sizes(nc, path, eager)
            complete = _complete_frames(nc)
        raw = xr.open_dataset(
            path,
            engine="netcdf4",
            # Times are simulated seconds, not dates: keep them as floats.
            decode_times=False,
            decode_timedelta=False,
            # Take every variable by name; "coordinates" attributes are for CF tools.
            decode_coords=False,
        )
        return _without_incomplete_frame(raw, complete, path)
    except (OSError, ValueError, RuntimeError, UnicodeDecodeError) as error:
        busy = busy_error(path, "open it when that run has ended, or meanwhile with "
                                "HDF5_USE_FILE_LOCKING=FALSE (data_schema.md)")
        if busy is not None:
            raise busy from error
        if isinstance(error, HistoryFormatError):
            raise
        raise HistoryFormatError(f"{path}: cannot be read as a netCDF file: {error}") from error


def _complete_frames(nc):
    """The frames with a time written (solver.core.layout.complete_frames), or None where
    that cannot be told here (no time, or an unreadable one: the value checks say so)."""
    if "time" not in nc.variables or schema.OBS_DIM not in nc.dimensions:
        return None
    try:
        return layout.complete_frames(nc)
    except (RuntimeError, OSError, ValueError):
        return None


def _without_incomplete_frame(raw, complete, path):
    """``raw`` without a last frame that its writer did not finish (killed while writing
    it: fields but no time; data_schema.md, *Writing guarantees*), with a warning."""
    if complete is None or complete >= raw.sizes[schema.OBS_DIM]:
        return raw
    n = raw.sizes[schema.OBS_DIM]
    warnings.warn(f"{path}: its last frame has no time (its writer was stopped while "
                  f"writing it): reading the {complete} complete frame(s) of {n}",
                  RuntimeWarning, stacklevel=4)
    return raw.isel({schema.OBS_DIM: slice(0, complete)})


def _disk_chunks(chunks):
    """Translate ``chunks`` from presented dimension names to on-disk ones."""
    if not isinstance(chunks, dict) or not chunks:
        return chunks  # None, "auto", an int, or {} (xarray: the on-disk chunks)
    # A dimension not named is not split: {"time": 1} means one whole frame per dask
    # chunk. (xarray would otherwise split it like the disk chunks, and thousands of
    # small tasks per frame cost far more than the reads.)
    disk = {schema.OBS_DIM: -1, schema.TRAJECTORY_DIM: -1}
    for dim, size in chunks.items():
        if dim == schema.SPACE_DIM:
            continue  # the components are separate variables on disk
        if dim not in schema.PRESENTED_TO_DISK_DIMS:
            raise ValueError(
                f"chunks: unknown dimension {dim!r}; use "
                f"{schema.TIME_DIM!r}, {schema.PARTICLE_DIM!r} or {schema.SPACE_DIM!r}"
            )
        disk[schema.PRESENTED_TO_DISK_DIMS[dim]] = size
    return disk


def _check_schema(raw, path):
    """Check a raw (on-disk names) Dataset against the schema.

    Returns
    -------
    dimension : int
    has_parent : bool
    has_energy : bool
        Whether the file has the energy budget (any of its variables: then all of them,
        as the schema says).

    Raises
    ------
    HistoryFormatError
        Listing every problem found.
    """
    problems = []

    feature_type = raw.attrs.get("featureType")
    if feature_type is None:
        problems.append(f"missing global attribute featureType (expected {schema.FEATURE_TYPE!r})")
    elif not isinstance(feature_type, str) or feature_type != schema.FEATURE_TYPE:
        problems.append(f"featureType is {feature_type!r}, expected {schema.FEATURE_TYPE!r}")

    missing_attrs = [
        name
        for name in schema.REQUIRED_FILE_ATTRIBUTES
        if name not in raw.attrs and name != "featureType"  # featureType: reported above
    ]
    if missing_attrs:
        problems.append(f"missing global attribute(s): {', '.join(missing_attrs)}")

    # The spatial dimension: from the attribute, else from whether z is there.
    inferred = 3 if "z" in raw.variables else 2
    dimension = inferred
    if "dimension" in raw.attrs:
        try:
            dimension = checks.check_dimension(raw.attrs, path)
        except HistoryFormatError as error:
            problems.append(str(error).removeprefix(f"{path}: "))
    if dimension == 2 and ("z" in raw.variables or "vz" in raw.variables):
        problems.append("dimension is 2 but the file has variable z or vz")

    has_parent = "parent" in raw.variables
    has_energy = any(name in raw.variables for name in schema.ENERGY_VARIABLES)
    for spec in schema.variables_for(dimension, has_parent, has_energy):
        problems.extend(_variable_problems(raw, spec, dimension))

    if problems:
        raise HistoryFormatError(
            f"{path}: not a particle history as described in data_schema.md: "
            + "; ".join(problems)
        )
    return dimension, has_parent, has_energy


def _variable_problems(raw, spec, dimension):
    """What is wrong with variable ``spec.name`` of ``raw`` (an empty list if nothing)."""
    if spec.name not in raw.variables:
        return [f"missing variable {spec.name!r} with dims {spec.dims}"]
    var = raw.variables[spec.name]
    problems = []
    if var.dims != spec.dims:
        problems.append(f"variable {spec.name!r} has dims {var.dims}, expected {spec.dims}")
    if not _dtype_matches(var.dtype, spec.dtype):
        expected = "float32 or float64" if spec.dtype == schema.PRECISION else spec.dtype
        problems.append(f"variable {spec.name!r} has dtype {var.dtype}, expected {expected}")
    units = spec.units_for(dimension)
    accepted = {units, schema.LEGACY_TIME_UNITS} if spec.name == "time" else {units}
    if units is not None and var.attrs.get("units") not in accepted:
        problems.append(
            f"variable {spec.name!r} has units {var.attrs.get('units')!r}, expected {units!r}"
        )
    return problems


def _dtype_matches(dtype, expected):
    if expected == schema.PRECISION:
        return np.dtype(dtype).name in schema.PRECISIONS
    return np.dtype(dtype) == np.dtype(expected)


# -- reading values, with their checks ---------------------------------------------------


def _read(raw, name, path, key=()):
    """``raw[name][key]`` as numpy; a chunk that cannot be read (a fletcher32 checksum
    mismatch, a truncated file) is a HistoryFormatError naming variable and frames."""
    try:
        return np.asarray(raw.variables[name][key].values)
    except (RuntimeError, OSError, ValueError) as error:
        raise HistoryFormatError(f"{path}: variable {name!r}{_frames_text(key)}: cannot be "
                                 f"read ({error}: a damaged chunk, a checksum (fletcher32) "
                                 "mismatch or a truncated file)") from error


def _frames_text(key):
    if not key:
        return ""
    rows = key[0]
    if isinstance(rows, slice):
        return f", frames {rows.start or 0} to {rows.stop - 1}" if rows.stop else ""
    return f", frame(s) {np.atleast_1d(rows).tolist()[:10]}"


def _frame_times(raw, path):
    """The 1-D frame times from the 2-D ``time(obs, trajectory)`` variable.

    Every particle that exists in a frame has the frame's time; the others are NaN.
    Reading one particle's column and, only for the frames where it is NaN, the whole
    row keeps this cheap on a large lazy file (no full read of ``time``).
    """
    if raw.variables["time"].ndim == 1:  # time(obs): one value per frame
        return np.array(_read(raw, "time", path), dtype=np.float64)
    times = np.array(_read(raw, "time", path, (slice(None), 0)), dtype=np.float64)
    missing = np.flatnonzero(np.isnan(times))
    if missing.size:
        rows = _read(raw, "time", path, (missing, slice(None)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no particle
            times[missing] = np.nanmax(rows, axis=1)
    return times


class _CheckedFrames:
    """A per-frame variable read chunk by chunk (dask ``from_array``), each chunk checked
    (:class:`flowstruct.io.checks.FrameBounds`) and its read errors named."""

    def __init__(self, raw, name, path, bounds):
        self.raw, self.name, self.path, self.bounds = raw, name, path, bounds
        var = raw.variables[name]
        self.shape, self.dtype, self.ndim = var.shape, var.dtype, var.ndim

    def __dask_tokenize__(self):
        stat = os.stat(self.path)
        return (self.path, self.name, stat.st_mtime_ns, stat.st_size)

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        values = _read(self.raw, self.name, self.path, key)
        first = (key[0].start or 0) if isinstance(key[0], slice) else 0
        self.bounds.check(self.name, values, first)
        return values


def _per_frame_data(raw, name, path, bounds, disk_chunks, edges=None):
    """The variable ``name`` as numpy (eager, every frame checked) or as a dask array
    (lazy: the first and last frames checked now, the others when read). ``edges``: a dict
    that gets, lazily, those two frames as read, ``edges[k][name]`` (checked whole later,
    without reading them again)."""
    if disk_chunks is None:
        values = _read(raw, name, path)
        bounds.check(name, values, 0)
        return values
    import dask.array as da

    n_obs = raw.sizes[schema.OBS_DIM]
    for k in sorted({0, n_obs - 1}):
        values = _read(raw, name, path, (slice(k, k + 1),))
        bounds.check(name, values, k)
        if edges is not None:
            edges.setdefault(k, {})[name] = values
    source = _CheckedFrames(raw, name, path, bounds)
    return da.from_array(source, chunks=_dask_chunks(raw, name, disk_chunks), lock=False,
                         asarray=True, meta=np.empty((0, 0), dtype=source.dtype),
                         name=f"{name}-{da.core.tokenize(source, disk_chunks)}")


def _dask_chunks(raw, name, disk_chunks):
    """dask chunks of variable ``name`` from the on-disk-named ``chunks``."""
    var = raw.variables[name]
    if isinstance(disk_chunks, dict):
        if not disk_chunks:  # {}: the on-disk chunks
            sizes = var.encoding.get("chunksizes")
            return tuple(sizes) if sizes else -1
        return tuple(disk_chunks.get(dim, -1) for dim in var.dims)
    return disk_chunks  # "auto" or an int


def _per_particle(raw, path, name, disk_chunks):
    values = _read(raw, name, path)
    if disk_chunks is None:
        return values
    import dask.array as da

    return da.from_array(values, chunks=_dask_chunks(raw, name, disk_chunks))


def _present(raw, dimension, has_parent, path, disk_chunks, has_energy=False):
    """Build the presented Dataset from a schema-checked raw one, checking its values."""
    attrs = dict(raw.attrs)
    h = checks.check_run_attrs(attrs, path, dimension)
    times = _frame_times(raw, path)
    checks.check_times(times, path)
    ids = _read(raw, "trajectory", path)
    kind, mass = _read(raw, "kind", path), _read(raw, "mass", path)
    checks.check_particles(ids, kind, mass, path)
    solver_made = str(attrs.get("source", "")).startswith(checks.SOLVER_SOURCE)
    declared = checks.domain_of(attrs, dimension, path)
    bounds = checks.FrameBounds(path, h, declared if solver_made else None, declared)

    def frames(names, edges=None):
        parts = [_per_frame_data(raw, n, path, bounds, disk_chunks, edges) for n in names]
        stack = np.stack if disk_chunks is None else _dask_stack
        return stack(parts, axis=-1)

    def particles(name):
        return _per_particle(raw, path, name, disk_chunks)

    edges = {}  # lazy: the first and last frames' components, as read for their checks
    position = frames(schema.POSITION_VARIABLES[dimension], edges)
    _check_whole_frames(position, bounds, edges, schema.POSITION_VARIABLES[dimension])
    return assemble(
        time=times,
        particle=ids,
        position=position,
        velocity=frames(schema.VELOCITY_VARIABLES[dimension]),
        density=frames(["density"])[..., 0],
        pressure=frames(["pressure"])[..., 0],
        mass=particles("mass"),
        kind=particles("kind"),
        parent=particles("parent") if has_parent else None,
        dimension=dimension,
        attrs=attrs,
        energy=_energy(raw, path) if has_energy else None,
    )


def _check_whole_frames(position, bounds, edges, names):
    """The checks on frames' whole positions (:meth:`checks.FrameBounds.check_positions`):
    every frame of an eager ``position``; lazily the first and last, from ``edges`` (as
    read for the per-component checks: nothing is read again). The other frames of a lazy
    open get the per-component checks only, when read."""
    if not edges:
        bounds.check_positions(position, 0)
        return
    for k, columns in sorted(edges.items()):
        bounds.check_positions(np.stack([columns[n] for n in names], axis=-1), k)


def _energy(raw, path):
    """The energy budget, one value per frame (a few numbers: read at once, lazy or not)."""
    return {name: np.asarray(_read(raw, name, path), dtype=np.float64)
            for name in schema.ENERGY_VARIABLES}


def _dask_stack(parts, axis):
    import dask.array as da

    return da.stack(parts, axis=axis)
