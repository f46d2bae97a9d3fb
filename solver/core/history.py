"""Write particle histories: a CF-1.11 trajectory netCDF file, one frame at a time.

The layout (variable names, dimensions, units) comes from :mod:`solver.core.schema`
and is documented in ``data_schema.md``; :func:`flowstruct.open_history` reads it.

Every frame is synced to disk as soon as it is written, so a run that is killed
between two frames leaves a valid file holding every frame written so far.

Examples
--------
>>> with HistoryWriter("run.nc", particle_id=ids, mass=m, kind=k, dimension=2,
...                    attrs=params) as writer:                    # doctest: +SKIP
...     for t, state in frames:
...         writer.write_frame(t, state.x, state.v, state.rho, state.p)
"""

import datetime
import errno
import os

import netCDF4
import numpy as np

from . import layout, schema
from .netcdf_lock import holding_netcdf_lock

#: Frames per chunk along ``obs``: one. Each frame is compressed once, when it is written
#: (a chunk of several frames would be decompressed and compressed again at every frame,
#: 2.6x the write time measured), and reading one frame reads nothing else.
CHUNK_FRAMES = 1
#: Particles per chunk along ``trajectory``: reading one particle's history decompresses
#: this many particles' worth of data per frame.
CHUNK_PARTICLES = 4096
#: Frames per chunk of the 1-D series along ``obs`` (``time``, the energy budget: a few
#: bytes a frame).
CHUNK_TIMES = 32
#: zlib level: 4, the lowest that keeps the default dam_break_3d history under 48 bytes
#: per fluid particle-frame since its flow is less damped (alpha 0.01); levels 1-3 are
#: 3-4% larger, 6 and 9 barely smaller and slower (data_schema.md *Storage*, measured with
#: benchmarks/history_size.py).
COMPLEVEL = 4
COMPRESSIONS = ("zlib", "zstd", None)
#: The layout written unless asked otherwise. "frames" while readers of the raw file
#: (flowstruct.batch, flowstruct.export.xdmf) still index time(obs, trajectory) and take
#: every particle's position from its own frame; "compact" once they read through
#: solver.core.layout.
DEFAULT_LAYOUT = schema.LAYOUT_COMPACT


def _attribute_value(key, value):
    """Convert one ``attrs`` entry to something netCDF can store as an attribute.

    bool -> int 0/1, tuple/list -> numpy array (bool elements -> 0/1), str and
    numbers as they are. None is handled by the caller (the attribute is omitted).
    """
    if isinstance(value, (bool, np.bool_)):
        return np.int32(int(value))
    if isinstance(value, str):
        return value
    if isinstance(value, (tuple, list, np.ndarray)):
        array = np.asarray(value)
        if array.dtype == bool:
            array = array.astype(np.int32)
        if array.dtype.kind not in "iuf":
            raise TypeError(
                f"attrs[{key!r}]: only numeric sequences can be stored as netCDF attributes, "
                f"got {value!r}"
            )
        return array
    if isinstance(value, (int, float, np.integer, np.floating)):
        return value
    raise TypeError(
        f"attrs[{key!r}]: cannot store a {type(value).__name__} as a netCDF attribute; "
        "use str, a number, a bool or a sequence of numbers"
    )


def _rewritten_in_place(options):
    """Storage options of a 1-D series along ``obs`` (:data:`CHUNK_TIMES` frames a chunk):
    checksummed but not compressed.

    Each frame rewrites the series' last chunk. Compressed, that chunk changes size and
    HDF5 moves it, and a run killed before the file's index follows (inside ``sync``)
    leaves an index pointing at stale bytes: a checksum error on reading, in a file that
    must stay valid up to its last frame. Uncompressed, the chunk keeps its size and place,
    so the old index still reads it whole.
    """
    kept = {key: value for key, value in options.items()
            if key not in ("compression", "complevel", "shuffle")}
    return {**kept, "chunksizes": (CHUNK_TIMES,)}


def _compression(compression):
    """The netCDF filter name (or None) from ``compression``: a name, or True/False."""
    if compression is True:
        return "zlib"
    if compression is False:
        return None
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
    return compression


def _set_attributes(var, spec, dimension):
    """The variable's attributes from its schema entry."""
    var.setncattr("long_name", spec.long_name)
    units = spec.units_for(dimension)
    if units is not None:
        var.setncattr("units", units)
    if spec.standard_name is not None:
        var.setncattr("standard_name", spec.standard_name)
    if spec.axis is not None:
        var.setncattr("axis", spec.axis)
    for key, value in spec.extra_attrs:
        if key == "flag_values":
            value = np.asarray(value, dtype=np.dtype(spec.dtype))  # the variable's type
        var.setncattr(key, value)


class HistoryWriter:
    """Write a particle history, one output frame at a time.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (overwritten if it exists).
    particle_id : array_like of int, shape (N,)
        Particle ids, unique. Every array given to :meth:`write_frame` has row ``k``
        for particle ``particle_id[k]``.
    mass : array_like of float, shape (N,)
        Particle masses [kg; kg m-1 per unit depth in 2D].
    kind : array_like of int, shape (N,)
        Particle kinds, see ``schema.KIND_NAMES`` (0 fluid, 1 boundary, 2 tracer).
    dimension : int
        2 or 3. A 2D file has no ``z`` and no ``vz``.
    attrs : dict
        Physical and numerical parameters, written as global attributes. Every name
        in ``schema.REQUIRED_ATTRIBUTES`` must be present (``dimension`` is filled in
        from the argument if missing). Bools are stored as 0/1, sequences as arrays,
        entries whose value is None are left out. Extra entries are written too.
    parent : array_like of int, shape (N,), optional
        Id of the particle each one was born from, ``schema.NO_PARENT`` (-1) for none.
        The ``parent`` variable exists only if this is given.
    title : str, optional
        The ``title`` attribute; a default naming the scene otherwise.
    dtype : str or numpy dtype, optional
        Float type of the positions and ``mass``: float32 or float64.
        Default: ``attrs["precision"]``.
    field_dtype : str or numpy dtype, optional
        Float type of the stored fields (velocity, density, pressure), the
        ``output_precision`` attribute. Default: ``attrs["output_precision"]``, else
        ``dtype``.
    layout : {"frames", "compact"}, optional
        ``schema.LAYOUTS``; default :data:`DEFAULT_LAYOUT`. "frames": every value of every
        frame, ``time(obs, trajectory)``; "compact": ``time(obs)`` and ``static_kinds``.
    static_kinds : tuple of int, default ()
        Compact layout: kinds whose particles never move (the solver's fixed walls,
        ``schema.STATIC_KINDS``): their position and velocity are stored in frame 0 only
        (the ``static_kinds`` attribute), and a later frame must give the same values.
        Ignored by the frames layout.
    compression : {"zlib", "zstd", None}, default "zlib"
        Filter of every variable, with byte shuffle (None: none). ``True``/``False``
        mean "zlib"/None. Every variable has fletcher32 checksums in any case.
    chunk_frames, chunk_particles : int, optional
        netCDF chunk shape of the per-frame variables; defaults :data:`CHUNK_FRAMES`
        and :data:`CHUNK_PARTICLES` (clipped to the number of particles).
    energy : bool, default False
        Create the energy-budget time series (``schema.ENERGY_VARIABLES``), one value per
        frame, given to :meth:`write_frame` as ``energy=``.

    Attributes
    ----------
    path : str
        The file being written.
    frames_written : int
        Frames written (and synced) so far.
    energy : bool
        Whether the file has the energy budget.
    """

    @holding_netcdf_lock
    def __init__(
        self,
        path,
        *,
        particle_id,
        mass,
        kind,
        dimension,
        attrs,
        parent=None,
        title=None,
        dtype=None,
        field_dtype=None,
        layout=None,
        static_kinds=(),
        compression="zlib",
        chunk_frames=None,
        chunk_particles=None,
        energy=False,
    ):
        self.path = str(path)
        self.frames_written = 0
        self._last_time = None
        self._staged = {}  # attributes for the next frame (set_attributes)
        self._dataset = None

        if dimension not in (2, 3):
            raise ValueError(f"{self.path}: dimension must be 2 or 3, got {dimension!r}")
        self.dimension = int(dimension)
        particle_id = self._check_particle_ids(particle_id)
        self.n_particles = particle_id.size
        attrs = self._complete_attrs(attrs, dtype, field_dtype)
        compression = _compression(compression)
        mass = self._per_particle("mass", mass, self.dtype)
        kind = self._check_kinds(self._per_particle("kind", kind, np.int8))
        self.layout = DEFAULT_LAYOUT if layout is None else layout
        if self.layout not in schema.LAYOUTS:
            raise ValueError(f"{self.path}: layout must be one of {schema.LAYOUTS}, "
                             f"got {layout!r}")
        self._legacy = self.layout == schema.LAYOUT_FRAMES
        self.static_kinds = () if self._legacy else tuple(int(k) for k in static_kinds)
        self._static = np.isin(kind, self.static_kinds)
        self._static_first = None  # frame 0's static positions and velocities
        if parent is not None:
            parent = self._per_particle("parent", parent, np.int64)

        n = self.n_particles
        chunk_frames = CHUNK_FRAMES if chunk_frames is None else int(chunk_frames)
        chunk_particles = CHUNK_PARTICLES if chunk_particles is None else int(chunk_particles)
        self._chunks = (max(1, chunk_frames), max(1, min(chunk_particles, n)))
        self.energy = bool(energy)
        self._create(attrs, title, compression, particle_id=particle_id, mass=mass, kind=kind,
                     parent=parent)

    # -- set-up -------------------------------------------------------------------------

    def _check_particle_ids(self, particle_id):
        """Non-empty, 1-D, integer and unique."""
        particle_id = np.asarray(particle_id)
        if particle_id.ndim != 1 or particle_id.size == 0:
            raise ValueError(
                f"{self.path}: particle_id must be a non-empty 1-D array, "
                f"got shape {particle_id.shape}"
            )
        if particle_id.dtype.kind not in "iu":
            raise ValueError(f"{self.path}: particle_id must be integers, got {particle_id.dtype}")
        if np.unique(particle_id).size != particle_id.size:
            raise ValueError(f"{self.path}: particle_id has repeated ids")
        return particle_id

    def _complete_attrs(self, attrs, dtype, field_dtype):
        """A copy of ``attrs`` with ``dimension``, ``precision`` and ``output_precision``
        filled in and checked, every required attribute present; sets :attr:`dtype` and
        :attr:`field_dtype`."""
        attrs = dict(attrs)
        attrs.setdefault("dimension", self.dimension)
        if int(attrs["dimension"]) != self.dimension:
            raise ValueError(
                f"{self.path}: attrs['dimension'] = {attrs['dimension']!r} contradicts "
                f"dimension = {self.dimension}"
            )
        self.dtype = self._choose_dtype(dtype, attrs)
        attrs.setdefault("precision", self.dtype.name)
        if field_dtype is None:
            field_dtype = attrs.get("output_precision") or self.dtype
        self.field_dtype = np.dtype(field_dtype)
        if self.field_dtype.name not in schema.PRECISIONS:
            raise ValueError(f"{self.path}: field_dtype must be float32 or float64, "
                             f"got {self.field_dtype.name}")
        attrs["output_precision"] = self.field_dtype.name
        missing = [name for name in schema.REQUIRED_ATTRIBUTES if attrs.get(name) is None]
        if missing:
            raise ValueError(
                f"{self.path}: attrs is missing required attribute(s) {', '.join(missing)} "
                "(see solver.core.schema.REQUIRED_ATTRIBUTES)"
            )
        return attrs

    def _check_kinds(self, kind):
        """Only the schema's kind codes."""
        unknown = sorted(set(np.unique(kind).tolist()) - set(schema.KIND_VALUES))
        if unknown:
            raise ValueError(
                f"{self.path}: kind has unknown code(s) {unknown}; "
                f"valid codes are {dict(zip(schema.KIND_VALUES, schema.KIND_NAMES))}"
            )
        return kind

    def _create(self, attrs, title, compression, *, particle_id, mass, kind, parent):
        """Create the file with its header and per-particle data; closed again on failure."""
        self._dataset = netCDF4.Dataset(self.path, "w", format="NETCDF4")
        try:
            self._define(attrs, title, parent is not None, compression)
            self._dataset["trajectory"][:] = particle_id.astype(np.int64)
            self._dataset["mass"][:] = mass
            self._dataset["kind"][:] = kind
            if parent is not None:
                self._dataset["parent"][:] = parent
            # The header and per-particle data are on disk before the first frame.
            self._dataset.sync()
        except BaseException:
            self._dataset.close()
            self._dataset = None
            raise

    def _choose_dtype(self, dtype, attrs):
        """Float type of the data: ``dtype`` if given, else ``attrs['precision']``."""
        precision = attrs.get("precision")
        if dtype is None:
            if precision is None:
                raise ValueError(
                    f"{self.path}: give dtype= or attrs['precision'] ('float32' or 'float64')"
                )
            dtype = precision
        dtype = np.dtype(dtype)
        if dtype.name not in schema.PRECISIONS:
            raise ValueError(
                f"{self.path}: data dtype must be float32 or float64, got {dtype.name}"
            )
        if precision is not None and np.dtype(precision) != dtype:
            raise ValueError(
                f"{self.path}: dtype={dtype.name} contradicts attrs['precision']={precision!r}"
            )
        return dtype

    def _per_particle(self, name, values, dtype):
        array = np.asarray(values)
        if array.shape != (self.n_particles,):
            raise ValueError(
                f"{self.path}: {name} must have shape ({self.n_particles},) like particle_id, "
                f"got {array.shape}"
            )
        return array.astype(dtype)

    def _define(self, attrs, title, has_parent, compression):
        """Create dimensions, variables and attributes, all from the schema table."""
        ds = self._dataset
        ds.createDimension(schema.OBS_DIM, None)  # UNLIMITED: one per frame, appended
        ds.createDimension(schema.TRAJECTORY_DIM, self.n_particles)

        scene = attrs.get("scene", "unnamed")
        code_version = attrs.get("code_version", "unknown")
        stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        ds.setncattr("Conventions", schema.CONVENTIONS)
        ds.setncattr("featureType", schema.FEATURE_TYPE)
        ds.setncattr("title", title if title is not None else f"SPH particle history: {scene}")
        ds.setncattr("source", f"flowstruct weakly compressible SPH solver {code_version}")
        ds.setncattr("history", f"{stamp} created by solver.core.history.HistoryWriter")
        if self.static_kinds:
            ds.setncattr("static_kinds", np.array(self.static_kinds, dtype=np.int32))
        for key, value in attrs.items():
            if value is None:
                continue
            ds.setncattr(key, _attribute_value(key, value))

        coordinates = " ".join(("time",) + schema.POSITION_VARIABLES[self.dimension])
        for spec in schema.variables_for(self.dimension, has_parent, self.energy):
            if spec.name in schema.ENERGY_VARIABLES:
                self._create_energy_variable(spec, compression)
                continue
            var = self._create_variable(spec, compression)
            _set_attributes(var, spec, self.dimension)
            if spec.fill_nan and spec.name not in ("time",) + schema.COMPONENTS:
                var.setncattr("coordinates", coordinates)

    def _create_energy_variable(self, spec, compression):
        """One energy time series (obs): ``coordinates = "time"`` where time is time(obs)
        (a frames-layout time(obs, trajectory) cannot be its coordinate)."""
        var = self._create_variable(spec, compression)
        _set_attributes(var, spec, self.dimension)
        if not self._legacy:
            var.setncattr("coordinates", "time")

    @holding_netcdf_lock
    def add_energy(self, compression="zlib"):
        """Give a reopened file without it the energy budget (NaN in its earlier frames)."""
        if self.energy:
            return
        for spec in schema.variables_for(self.dimension, has_energy=True):
            if spec.name in schema.ENERGY_VARIABLES and spec.name not in self._dataset.variables:
                self._create_energy_variable(spec, _compression(compression))
        self.energy = True

    def _create_variable(self, spec, compression):
        """One variable: its dtype, fill value, chunks, filter and fletcher32 checksums."""
        dtype = self._dtype_of(spec)
        # Checksums on every variable: a damaged chunk is an error when read, not data.
        options = {"fletcher32": True}
        if compression is not None:
            options.update(compression=compression, complevel=COMPLEVEL, shuffle=True)
        if spec.fill_nan:
            options["fill_value"] = dtype.type(np.nan)
        dims = spec.dims
        if spec.name == "time" and not self._legacy:
            dims = schema.COMPACT_TIME_DIMS  # one per frame, never missing: no fill
            options.pop("fill_value")
        if dims == (schema.OBS_DIM, schema.TRAJECTORY_DIM):
            options["chunksizes"] = self._chunks  # by frame
        elif dims == (schema.OBS_DIM,):
            options = _rewritten_in_place(options)
        return self._dataset.createVariable(spec.name, dtype, dims, **options)

    def _dtype_of(self, spec):
        if spec.dtype != schema.PRECISION:
            return np.dtype(spec.dtype)
        return self.field_dtype if spec.name in schema.FIELD_VARIABLES else self.dtype

    @classmethod
    @holding_netcdf_lock
    def reopen(cls, path):
        """Open an existing history to append frames to it (a resumed run).

        The particles, dimension, precisions and layout (legacy or current) are the
        file's; :attr:`frames_written` counts the frames already there, and a new frame
        must come after the last one.
        """
        if not os.path.isfile(path):  # netCDF4's "a" would create an empty file
            raise FileNotFoundError(errno.ENOENT, f"{path}: no history to append to")
        self = cls.__new__(cls)
        self.path = str(path)
        self._dataset = netCDF4.Dataset(self.path, "a")
        ds = self._dataset
        self.dimension = int(ds.getncattr("dimension"))
        self.n_particles = ds.dimensions[schema.TRAJECTORY_DIM].size
        self.dtype = np.dtype(ds["x"].dtype)
        self.field_dtype = np.dtype(ds["density"].dtype)
        # an interrupted frame's slot is written again (solver.core.layout.complete_frames)
        self.frames_written = layout.complete_frames(ds)
        self._legacy = layout.is_legacy(ds)
        self.layout = schema.LAYOUT_FRAMES if self._legacy else schema.LAYOUT_COMPACT
        self.static_kinds = layout.static_kinds(ds)
        self._static = layout.static_mask(ds)
        self._static_first = None
        self._last_time = None
        self._staged = {}  # attributes for the next frame (set_attributes)
        self.energy = all(name in ds.variables for name in schema.ENERGY_VARIABLES)
        if self.frames_written:
            self._last_time = float(layout.frame_times(ds)[self.frames_written - 1])
            first = layout.read_frame(ds, 0, self.dimension)
            self._static_first = (first.position[self._static], first.velocity[self._static])
        return self

    @holding_netcdf_lock
    def read_frame(self, k) -> layout.Frame:
        """Frame ``k`` as written (:func:`solver.core.layout.read_frame`), with its energy."""
        self._dataset.set_auto_mask(False)
        return layout.read_frame(self._dataset, k, self.dimension)

    @holding_netcdf_lock
    def particles(self) -> tuple:
        """``(mass, kind)`` of every particle as stored (float64, int8)."""
        ds = self._dataset
        return (np.asarray(ds["mass"][:], dtype=np.float64),
                np.asarray(ds["kind"][:], dtype=np.int8))

    @holding_netcdf_lock
    def set_energy(self, k, energy):
        """Set frame ``k``'s energy budget (a frame already written; see :meth:`write_frame`)."""
        if not 0 <= k < self.frames_written:
            raise IndexError(f"{self.path}: frame {k} is not written")
        for name, value in self._energy_values(energy).items():
            self._dataset[name][k] = value

    def set_attributes(self, attrs):
        """Set (or replace) global attributes with the next frame: they are written with
        its time, after its fields are on disk (:meth:`write_frame`), so that a kill
        inside a frame leaves the previous frame's attributes (the run's state at it,
        solver.resume), or on :meth:`close`."""
        for key, value in attrs.items():
            if value is not None:
                self._staged[key] = _attribute_value(key, value)

    def _write_staged(self):
        for key, value in self._staged.items():
            self._dataset.setncattr(key, value)
        self._staged = {}

    # -- writing ------------------------------------------------------------------------

    @holding_netcdf_lock
    def write_frame(self, time, position, velocity, density, pressure, exists=None,
                    energy=None):
        """Append one output frame and sync it to disk.

        Parameters
        ----------
        time : float
            Simulated time [s]; must be finite and larger than the previous frame's.
        position, velocity : array_like, shape (N, dimension)
            Row ``k`` is particle ``particle_id[k]``.
        density, pressure : array_like, shape (N,)
            Density [kg m-3] and pressure [Pa].
        exists : array_like of bool, shape (N,), optional
            False for particles that do not exist in this frame (not yet born, or
            removed): they are stored as NaN. Default: every particle exists.
        energy : mapping of str to float, optional
            The frame's energy budget, by name (``schema.ENERGY_VARIABLES``); only for a
            file with it (``energy=True``). A name not given (or no mapping) is NaN.
        """
        if self._dataset is None:
            raise RuntimeError(f"{self.path}: write_frame on a closed HistoryWriter")
        time = float(time)
        if not np.isfinite(time):
            raise ValueError(f"{self.path}: frame time must be finite, got {time}")
        if self._last_time is not None and time <= self._last_time:
            raise ValueError(
                f"{self.path}: frame times must increase: got {time} after {self._last_time}"
            )
        n, dim = self.n_particles, self.dimension
        position = self._frame_array("position", position, (n, dim), self.dtype)
        velocity = self._frame_array("velocity", velocity, (n, dim), self.field_dtype)
        density = self._frame_array("density", density, (n,), self.field_dtype)
        pressure = self._frame_array("pressure", pressure, (n,), self.field_dtype)
        exists = self._exists(exists)
        energy = self._energy_values(energy)
        position, velocity = self._without_static(position, velocity)

        frame = self.frames_written
        ds = self._dataset
        columns = {
            **dict(zip(schema.POSITION_VARIABLES[dim], position.T)),
            **dict(zip(schema.VELOCITY_VARIABLES[dim], velocity.T)),
            "density": density,
            "pressure": pressure,
        }
        for name, values in columns.items():
            ds[name][frame, :] = np.where(exists, values, np.nan)
        for name, value in energy.items():
            ds[name][frame] = value
        # The fields on disk first, then the time that makes the frame complete
        # (solver.core.layout.complete_frames): a kill at any moment leaves every frame
        # with a time whole, and at most a last frame without one, which readers skip.
        ds.sync()
        self._write_staged()
        if self._legacy:  # the frames layout (a resumed file keeps its own)
            ds["time"][frame, :] = np.where(exists, time, np.nan)
        else:
            ds["time"][frame] = time
        ds.sync()
        self.frames_written += 1
        self._last_time = time

    def _energy_values(self, energy):
        """``energy`` checked: known names, a file with the budget; every name, NaN if not
        given (none for a file without the budget)."""
        if not self.energy:
            if energy:
                raise ValueError(f"{self.path}: energy given for a file without the energy "
                                 "budget (HistoryWriter(..., energy=True))")
            return {}
        energy = dict(energy or {})
        unknown = sorted(set(energy) - set(schema.ENERGY_VARIABLES))
        if unknown:
            raise ValueError(f"{self.path}: unknown energy variable(s) {unknown}; expected "
                             f"{schema.ENERGY_VARIABLES}")
        return {name: float(energy.get(name, np.nan)) for name in schema.ENERGY_VARIABLES}

    def _exists(self, exists):
        """``exists`` checked: bool (N,), some particle, every static particle."""
        n = self.n_particles
        if exists is None:
            return np.ones(n, dtype=bool)
        exists = np.asarray(exists)
        if exists.shape != (n,) or exists.dtype != bool:
            raise ValueError(
                f"{self.path}: exists must be a bool array of shape ({n},), "
                f"got {exists.dtype} {exists.shape}"
            )
        if not exists.any():
            raise ValueError(f"{self.path}: at least one particle must exist in a frame")
        if not self._legacy and not exists[self._static].all():
            # Their position is frame 0's in every frame: they cannot come and go.
            raise ValueError(f"{self.path}: static particles (kinds {self.static_kinds}) "
                             "must exist in every frame")
        return exists

    def _without_static(self, position, velocity):
        """Position and velocity to store: after frame 0, the fill value (NaN) for static
        particles, which must not have moved (else their frames would be lost)."""
        static = self._static
        if self._legacy or not static.any():
            return position, velocity
        if self._static_first is None:
            self._static_first = (position[static].copy(), velocity[static].copy())
            return position, velocity
        x0, v0 = self._static_first
        if not (np.array_equal(position[static], x0) and np.array_equal(velocity[static], v0)):
            raise ValueError(f"{self.path}: frame {self.frames_written}: a static particle "
                             f"(kinds {self.static_kinds}) moved; their position and "
                             "velocity are stored in frame 0 only")
        position, velocity = position.copy(), velocity.copy()
        position[static] = np.nan
        velocity[static] = np.nan
        return position, velocity

    def _frame_array(self, name, values, shape, dtype):
        array = np.asarray(values)
        if array.shape != shape:
            raise ValueError(
                f"{self.path}: frame {self.frames_written}: {name} must have shape {shape}, "
                f"got {array.shape}"
            )
        return array.astype(dtype, copy=False)

    @holding_netcdf_lock
    def close(self):
        """Close the file (safe to call more than once)."""
        if self._dataset is not None:
            self._write_staged()
            self._dataset.close()
            self._dataset = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        self.close()
        return False

    def __repr__(self):
        state = "closed" if self._dataset is None else "open"
        return (
            f"HistoryWriter({self.path!r}, particles={self.n_particles}, "
            f"dimension={self.dimension}, frames_written={self.frames_written}, {state})"
        )
