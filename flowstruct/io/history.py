"""Read particle histories into xarray, or build the same Dataset from arrays.

:func:`open_history` reads the CF-1.11 trajectory file that the solver writes
(layout in ``data_schema.md``, table in :mod:`solver.core.schema`) and presents it
as an :class:`xarray.Dataset` with dimensions ``time``, ``particle`` and ``space``.
:func:`from_arrays` builds the same structure from in-memory arrays, so analysis
code can run on data that did not come from the solver.
"""

import os
import warnings

import numpy as np
import xarray as xr

from solver.core import layout, schema
from solver.core.netcdf_lock import NETCDF_LOCK
from solver.core.output_guard import busy_error

from . import checks, history_layout


class HistoryFormatError(ValueError):
    """A file that is not a particle history as documented in data_schema.md."""


# -- reading ------------------------------------------------------------------------------


def open_history(path, chunks=None, *, format=None, **reader_options):
    """Open a particle-history file, or another code's output, as an xarray Dataset.

    Parameters
    ----------
    path : str or os.PathLike, or a list of them
        A file written by :class:`solver.core.history.HistoryWriter`, or other codes'
        output (a file, a folder or a glob: PySPH, DualSPHysics, VTK XML series), whose
        format is told from the files' contents (:mod:`flowstruct.io.readers.detect`).
    format : str, optional
        Force a reader: "history", "pysph", "dualsphysics" or "vtk_xml".
    **reader_options
        Keywords of that reader where the files lack something (e.g. ``kernel``,
        ``smoothing_length``, ``spacing``, ``time_out``). Without ``format`` and reader
        options, those of an enclosing :func:`flowstruct.io.readers.detect.reader_options`
        block are used (the commands' ``--reader-option``).
    chunks : dict, int, str or None, optional
        None (default): read everything into memory (numpy-backed) and close the file.
        Otherwise the Dataset is lazy and dask-backed, with these chunks, given with
        the presented dimension names, e.g. ``{"time": 1}`` (one whole frame per
        chunk) or ``{"time": 10, "particle": 4096}``. A dimension not named is not
        split; ``{}`` uses the on-disk chunks; ``space`` is never split. Call
        ``ds.close()`` when done with a lazy Dataset.

    Returns
    -------
    xarray.Dataset
        Coordinates ``time`` (time,) [s], ``particle`` (particle,), ``space`` (space,)
        with labels "x", "y"[, "z"]; data variables ``position`` and ``velocity``
        (time, particle, space), ``density`` and ``pressure`` (time, particle),
        ``mass``, ``kind`` and, if the file has it, ``parent`` (particle,); if the file
        has the energy budget, ``kinetic_energy``, ``potential_energy``,
        ``compressional_energy`` and ``dissipated_energy`` (time,). A particle that does
        not exist in a frame is NaN there. ``ds.attrs`` holds the file's
        global attributes (the run parameters).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    HistoryFormatError
        If ``path`` is not a regular file (a FIFO, a device, a folder: before opening it),
        if the file is not netCDF, does not match the schema or holds values no run
        can have; the message names the file, the variable or attribute and what was
        expected (:mod:`flowstruct.io.checks`).

    Notes
    -----
    What is checked, and when:

    - before the file is opened: a regular file (``os.stat``);
    - before anything is read: no empty dimension (zero frames or particles), and no
      variable (nor, eager, all of them) larger than the file can hold;
    - fully at open (small): ``time`` (finite, strictly increasing), particle ids
      (unique), ``kind`` (known codes), ``mass`` (finite, > 0; >= 0 for tracers),
      some fluid or tracer particle, ``dimension`` (2 or 3), ``kernel``,
      ``smoothing_length`` (finite, > 0, between 1e-12 of the domain's extent and the
      extent, and a neighbour grid of at most 1e8 cells over the domain),
      ``domain_lower``/``domain_upper``, ``periodic`` (one flag per axis);
    - per-frame values (no inf; velocity, density, pressure within 1e30; density > 0;
      positions inside the declared domain, with a tolerance of half its extent, for the
      solver's histories, else spanning at most 1e12 smoothing lengths): every frame
      when eager; when lazy, the first and last frames at open and every other frame
      when its chunk is read (the error names the frame);
    - whole frames' positions (some particle exists, not all at one point, a neighbour
      grid of at most 1e8 cells over them): every frame when eager, the first and last
      frames when lazy (:meth:`flowstruct.io.checks.FrameBounds.check_positions`);
    - a chunk that cannot be read (a fletcher32 checksum mismatch, a truncated file) is
      a HistoryFormatError naming the variable and frames, at open or when read.

    Other codes' output is checked by its reader; ``ds.attrs["input_format"]`` says
    which format was read.
    """
    from .readers.detect import current_options, open_any

    context = current_options() if format is None and not reader_options else {}
    if isinstance(path, (str, os.PathLike)) and not any(c in os.fspath(path) for c in "*?[") \
            and not os.path.exists(path):
        raise FileNotFoundError(f"{os.fspath(path)}: no such particle-history file")
    return open_any(path, format=format or context.get("format"), chunks=chunks,
                    context_options=context.get("options"), **reader_options)


def _open_netcdf_history(path, chunks):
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
    return _assemble(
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


def _variable_attrs(name, dimension):
    spec = schema.PRESENTED_BY_NAME[name]
    attrs = {"long_name": spec.long_name}
    units = spec.units_for(dimension)
    if units is not None:
        attrs["units"] = units
    if name == "kind":
        attrs["flag_values"] = np.array(schema.KIND_VALUES, dtype=np.int8)
        attrs["flag_meanings"] = " ".join(schema.KIND_NAMES)
    return attrs


def _assemble(
    *, time, particle, position, velocity, density, pressure, mass, kind, parent, dimension, attrs,
    energy=None,
):
    """The one place that lays out the presented Dataset (for open_history and from_arrays).

    ``energy``: the energy budget by variable name, one value per frame, or None.
    """
    frame = (schema.TIME_DIM, schema.PARTICLE_DIM)
    vector = (schema.TIME_DIM, schema.PARTICLE_DIM, schema.SPACE_DIM)
    per_particle = (schema.PARTICLE_DIM,)
    data_vars = {
        "position": (vector, position, _variable_attrs("position", dimension)),
        "velocity": (vector, velocity, _variable_attrs("velocity", dimension)),
        "density": (frame, density, _variable_attrs("density", dimension)),
        "pressure": (frame, pressure, _variable_attrs("pressure", dimension)),
        "mass": (per_particle, mass, _variable_attrs("mass", dimension)),
        "kind": (per_particle, kind, _variable_attrs("kind", dimension)),
    }
    if parent is not None:
        data_vars["parent"] = (per_particle, parent, _variable_attrs("parent", dimension))
    for name, values in (energy or {}).items():
        data_vars[name] = ((schema.TIME_DIM,), values, _variable_attrs(name, dimension))
    coords = {
        schema.TIME_DIM: (
            schema.TIME_DIM, np.asarray(time, dtype=np.float64), _variable_attrs("time", dimension)
        ),
        schema.PARTICLE_DIM: (
            schema.PARTICLE_DIM, np.asarray(particle, dtype=np.int64),
            _variable_attrs("particle", dimension),
        ),
        schema.SPACE_DIM: (
            schema.SPACE_DIM, np.array(schema.COMPONENTS[:dimension]),
            _variable_attrs("space", dimension),
        ),
    }
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


# -- building from arrays -------------------------------------------------------------------


def from_arrays(
    position,
    velocity,
    mass,
    density,
    smoothing_length,
    *,
    pressure=None,
    time=None,
    kind=None,
    particle=None,
    parent=None,
    kernel="wendland_c2",
    energy=None,
    **attrs,
):
    """Build a Dataset shaped like :func:`open_history`'s from in-memory arrays.

    Parameters
    ----------
    position, velocity : array_like, shape (particle, space) or (time, particle, space)
        One frame or many; ``space`` is 2 or 3 and sets the dimension.
    mass : array_like, shape (particle,), or scalar
        Particle masses [kg; kg m-1 in 2D]. A scalar is the mass of every particle.
    density : array_like, shape (particle,) or (time, particle)
        Density [kg m-3], one row per frame like ``position``.
    smoothing_length : float
        Smoothing length h [m] (stored as the ``smoothing_length`` attribute).
    pressure : array_like, shape like ``density``, optional
        Pressure [Pa]; NaN if not given.
    time : float or array_like, shape (time,), optional
        Frame times [s]; default 0 for one frame, 0, 1, 2, ... for many.
    kind : array_like of int, shape (particle,), optional
        Particle kinds (0 fluid, 1 boundary, 2 tracer); default all fluid.
    particle : array_like of int, shape (particle,), optional
        Particle ids; default 0 .. n-1.
    parent : array_like of int, shape (particle,), optional
        Parent particle id of each particle (a tracer's parent), -1 for none; stored as
        the ``parent`` variable like a history written with parents. Default: no
        ``parent`` variable.
    kernel : str, default "wendland_c2"
        Kernel name, stored as the ``kernel`` attribute.
    energy : mapping of str to array_like, shape (time,), optional
        The energy budget like a solver history's: every name of
        ``solver.core.schema.ENERGY_VARIABLES``, one value per frame [J; J m-1 in 2D].
        Default: none.
    **attrs
        Further global attributes (e.g. ``rho0=1000.0``), stored as given.

    Returns
    -------
    xarray.Dataset
        Same variables, coordinates and attribute names as :func:`open_history`;
        attrs ``kernel``, ``dimension``, ``smoothing_length`` and ``precision`` are set.
    """
    position, single_frame = _frames_of(position)
    n_time, n_particle, dimension = position.shape
    dtype = position.dtype if position.dtype.name in schema.PRECISIONS else np.dtype(np.float64)
    position = position.astype(dtype, copy=False)
    frames = {"dtype": dtype, "single_frame": single_frame}
    velocity = _per_frame("velocity", velocity, (n_time, n_particle, dimension), **frames)
    density = _per_frame("density", density, (n_time, n_particle), **frames)
    if pressure is None:
        pressure = np.full((n_time, n_particle), np.nan, dtype=dtype)
    else:
        pressure = _per_frame("pressure", pressure, (n_time, n_particle), **frames)
    # Checked in this order (as before the split): with several problems, the same first one.
    mass = _masses(mass, n_particle, dtype)
    time = _frame_times_given(time, n_time)
    kind = _kinds(kind, n_particle)
    particle = _particle_ids(particle, n_particle)
    parent = None if parent is None else _parents(parent, particle)
    energy = None if energy is None else _energy_given(energy, n_time)
    smoothing_length = np.asarray(smoothing_length, dtype=np.float64)
    if smoothing_length.ndim != 0 or not smoothing_length > 0:
        raise ValueError(f"smoothing_length must be one positive number, got {smoothing_length}")
    if "dimension" in attrs and int(attrs["dimension"]) != dimension:
        raise ValueError(
            f"dimension={attrs['dimension']!r} contradicts position, which has {dimension} components"
        )
    all_attrs = {
        "kernel": kernel,
        "dimension": dimension,
        "smoothing_length": float(smoothing_length),
        "precision": dtype.name,
    }
    all_attrs.update(attrs)
    return _assemble(
        time=time,
        particle=particle,
        position=position,
        velocity=velocity,
        density=density,
        pressure=pressure,
        mass=mass,
        kind=kind,
        parent=parent,
        dimension=dimension,
        attrs=all_attrs,
        energy=energy,
    )


def _energy_given(energy, n_time):
    """Every energy-budget series, float64, one value per frame."""
    if set(energy) != set(schema.ENERGY_VARIABLES):
        raise ValueError(f"energy must have exactly {schema.ENERGY_VARIABLES}, got {sorted(energy)}")
    out = {}
    for name in schema.ENERGY_VARIABLES:
        out[name] = np.atleast_1d(np.asarray(energy[name], dtype=np.float64))
        if out[name].shape != (n_time,):
            raise ValueError(f"energy[{name!r}] must have shape ({n_time},) (one per frame), "
                             f"got {out[name].shape}")
    return out


def _frames_of(position):
    """``position`` as (time, particle, space), and whether it was given as one frame."""
    position = np.asarray(position)
    if position.ndim not in (2, 3):
        raise ValueError(
            "position must have shape (particle, space) or (time, particle, space), "
            f"got {position.shape}"
        )
    single_frame = position.ndim == 2
    if single_frame:
        position = position[np.newaxis]
    dimension = position.shape[-1]
    if dimension not in (2, 3):
        raise ValueError(f"position: the last axis (space) must have length 2 or 3, got {dimension}")
    return position, single_frame


def _per_frame(name, values, shape, *, dtype, single_frame):
    """A per-frame array shaped like ``position`` (one frame given as one frame)."""
    array = np.asarray(values, dtype=dtype)
    if single_frame:
        array = array[np.newaxis]
    if array.shape != shape:
        expected = shape[1:] if single_frame else shape
        actual = array.shape[1:] if single_frame else array.shape
        raise ValueError(f"{name} must have shape {expected} like position, got {actual}")
    return array


def _masses(mass, n_particle, dtype):
    """One mass per particle (a scalar is every particle's)."""
    mass = np.asarray(mass, dtype=dtype)
    if mass.ndim == 0:
        mass = np.full(n_particle, mass, dtype=dtype)
    if mass.shape != (n_particle,):
        raise ValueError(f"mass must be a scalar or have shape ({n_particle},), got {mass.shape}")
    return mass


def _frame_times_given(time, n_time):
    """One time per frame; default 0, 1, 2, ..."""
    if time is None:
        time = np.arange(n_time, dtype=np.float64)
    time = np.atleast_1d(np.asarray(time, dtype=np.float64))
    if time.shape != (n_time,):
        raise ValueError(f"time must have shape ({n_time},) (one per frame), got {time.shape}")
    return time


def _kinds(kind, n_particle):
    """One kind code of the schema per particle; default all fluid."""
    if kind is None:
        kind = np.full(n_particle, schema.KIND_FLUID, dtype=np.int8)
    kind = np.asarray(kind, dtype=np.int8)
    if kind.shape != (n_particle,):
        raise ValueError(f"kind must have shape ({n_particle},), got {kind.shape}")
    unknown = sorted(set(np.unique(kind).tolist()) - set(schema.KIND_VALUES))
    if unknown:
        raise ValueError(f"kind has unknown code(s) {unknown}; valid codes are {schema.KIND_VALUES}")
    return kind


def _particle_ids(particle, n_particle):
    """``n_particle`` unique int64 ids; default 0 .. n-1."""
    if particle is None:
        particle = np.arange(n_particle, dtype=np.int64)
    particle = np.asarray(particle, dtype=np.int64)
    if particle.shape != (n_particle,) or np.unique(particle).size != n_particle:
        raise ValueError(f"particle must be {n_particle} unique ids, got shape {particle.shape}")
    return particle


def _parents(parent, particle):
    """Each particle's parent id (``schema.NO_PARENT``, -1, for none), among ``particle``."""
    n_particle = particle.size
    parent = np.asarray(parent)
    if parent.shape != (n_particle,) or not np.issubdtype(parent.dtype, np.integer):
        raise ValueError(f"parent must be {n_particle} integer ids (-1 for none), got "
                         f"shape {parent.shape} and dtype {parent.dtype}")
    parent = parent.astype(np.int64)
    unknown = np.setdiff1d(parent[parent != schema.NO_PARENT], particle)
    if unknown.size:
        raise ValueError(f"parent: id(s) {unknown[:10].tolist()} are not particle ids "
                         "(use -1 for no parent)")
    return parent
