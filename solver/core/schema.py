"""The particle-history file format: one table used by the writer and the reader.

The solver writes its output with :class:`solver.core.history.HistoryWriter` and the
analysis toolkit reads it with :func:`flowstruct.open_history`. Both take every
name, dimension, dtype, unit and description from this module, and
``data_schema.md`` documents the same tables (a test checks that they agree).

The file is a CF-1.11 discrete sampling geometry: ``featureType = "trajectory"``,
time-aligned incomplete multidimensional layout. Each particle is a trajectory;
the ``obs`` dimension is the output frame index, the same for every particle, and
a particle that does not exist in a frame (born later, or removed) is NaN there.
The variable table below is written for the ``"frames"`` layout: every value of every
frame, and ``time(obs, trajectory)``. The ``"compact"`` layout (:data:`LAYOUTS`, the
solver's default since 2026-12) differs in two ways: ``time(obs)``, one value per frame
(CF 9.3.1 / H.4: trajectories sharing their times), and static particles (the kinds of
the ``static_kinds`` attribute; the solver's fixed walls, :data:`STATIC_KINDS`) with their
position and velocity in frame 0 only, the fill value in later frames.
:mod:`solver.core.layout` reads both.

This module is pure Python on purpose (no numpy, no netCDF) so that it can be
imported anywhere, cheaply.
"""

from dataclasses import dataclass

# --- particle kinds (stored in the int8 ``kind`` variable) -----------------------------
KIND_FLUID = 0
KIND_BOUNDARY = 1
KIND_TRACER = 2
KIND_NAMES = ("fluid", "boundary", "tracer")
KIND_VALUES = (KIND_FLUID, KIND_BOUNDARY, KIND_TRACER)
#: Solver-internal, never written: fluid still inside an inlet nozzle, moving with the
#: jet's prescribed velocity (a neighbour of the fluid, with no forces of its own). Files
#: record these particles as KIND_FLUID: they become free fluid when they leave the nozzle.
KIND_INLET = 3

#: Kinds whose position and velocity never change in the solver (fixed walls): it writes
#: them in frame 0 only, the fill value in every later frame (the ``static_kinds`` global
#: attribute lists the kinds a file so stores; absent: none).
STATIC_KINDS = (KIND_BOUNDARY,)

#: On-disk layouts: "compact" (the default: time(obs); static particles in frame 0 only)
#: and "frames" (every value of every frame, time(obs, trajectory)).
LAYOUT_FRAMES = "frames"
LAYOUT_COMPACT = "compact"
LAYOUTS = (LAYOUT_FRAMES, LAYOUT_COMPACT)

#: Value of ``parent`` for a particle that has no parent (not born from another one).
NO_PARENT = -1

# --- CF identity ----------------------------------------------------------------------
CONVENTIONS = "CF-1.11"
FEATURE_TYPE = "trajectory"

# Time is simulated seconds since the start of the run, stored as a duration ("s"), not as
# a CF reference time ("seconds since <epoch>"): every CF reader, plain xarray among them,
# decodes a reference time into calendar dates, and 1970 dates mean nothing for a
# simulation. Without standard_name "time" or axis "T" (which CF ties to a reference
# time) the file stays CF-1.11 compliant (data_schema.md, "Time").
TIME_UNITS = "s"
#: The units of histories written before 2026-12-25; they still open (flowstruct reads
#: time undecoded).
LEGACY_TIME_UNITS = "seconds since 1970-01-01 00:00:00"

# --- dimensions -----------------------------------------------------------------------
OBS_DIM = "obs"  # on disk: output frame index (UNLIMITED, appended one frame at a time)
TRAJECTORY_DIM = "trajectory"  # on disk: one per particle
TIME_DIM = "time"  # as presented by open_history
PARTICLE_DIM = "particle"  # as presented by open_history
SPACE_DIM = "space"  # as presented by open_history: labels "x", "y"[, "z"]

#: ``time`` of the compact layout.
COMPACT_TIME_DIMS = (OBS_DIM,)

#: Maps presented dimension names to on-disk ones (used to translate ``chunks``).
PRESENTED_TO_DISK_DIMS = {TIME_DIM: OBS_DIM, PARTICLE_DIM: TRAJECTORY_DIM}

#: Spatial component names, in order; a 2D file has the first two only.
COMPONENTS = ("x", "y", "z")

#: dtype placeholder: the floating-point precision of the run ("float32" or "float64").
PRECISION = "precision"
PRECISIONS = ("float32", "float64")

# When a variable is present.
ALWAYS = "always"
ONLY_3D = "3d"  # z and vz: absent from 2D files
ONLY_WITH_PARENT = "parent"  # parent: only when the writer was given one
#: The energy budget: in files whose writer recorded it (the solver's, from this version);
#: absent from older files and other codes' files, which still open.
ONLY_WITH_ENERGY = "energy"


@dataclass(frozen=True)
class _Described:
    """What every variable spec states first: name, dims, dtype, units, long_name and
    meaning (:class:`VariableSpec`, :class:`PresentedSpec`, which add ``units_2d``)."""

    name: str
    dims: tuple
    dtype: str
    units: str | None
    long_name: str
    meaning: str

    def units_for(self, dimension):
        """Units of this variable in a file (or Dataset) of the given spatial dimension."""
        if dimension == 2 and self.units_2d is not None:
            return self.units_2d
        return self.units


@dataclass(frozen=True)
class VariableSpec(_Described):
    """One variable as stored on disk.

    Attributes
    ----------
    name : str
        Variable name in the netCDF file.
    dims : tuple of str
        Dimensions on disk.
    dtype : str
        ``"int64"``, ``"int8"``, ``"float64"`` or :data:`PRECISION` (the run's float type).
    units : str or None
        UDUNITS string; None for ids and flags (no units attribute is written).
    long_name : str
        The ``long_name`` attribute.
    meaning : str
        A sentence for the documentation.
    presented_as : str
        Name of the variable open_history builds from this one.
    standard_name : str or None
        CF standard name, only where a real one applies.
    axis : str or None
        CF ``axis`` attribute.
    when : str
        :data:`ALWAYS`, :data:`ONLY_3D`, :data:`ONLY_WITH_PARENT` or
        :data:`ONLY_WITH_ENERGY`.
    units_2d : str or None
        Units in 2D files when they differ (mass is per unit depth in 2D).
    extra_attrs : tuple of (str, object)
        Further attributes written as they are (e.g. ``positive``, ``cf_role``).
    fill_nan : bool
        True for per-frame variables: ``_FillValue = NaN`` where a particle does not exist.
    """

    presented_as: str
    standard_name: str | None = None
    axis: str | None = None
    when: str = ALWAYS
    units_2d: str | None = None
    extra_attrs: tuple = ()
    fill_nan: bool = False

    def present_in(self, dimension, has_parent, has_energy=False):
        """Whether a file of this dimension (with or without parent, with or without the
        energy budget) has this variable."""
        if self.when == ONLY_3D:
            return dimension == 3
        if self.when == ONLY_WITH_PARENT:
            return has_parent
        if self.when == ONLY_WITH_ENERGY:
            return has_energy
        return True


# x and y carry no ``axis`` attribute: the IOOS compliance checker takes any variable
# with axis X / Y for a longitude / latitude and then wants degrees. z keeps axis Z.
_FRAME = (OBS_DIM, TRAJECTORY_DIM)
_PER_PARTICLE = (TRAJECTORY_DIM,)
_SERIES = (OBS_DIM,)

#: The fluid's energy budget, one value per frame (time series over ``obs``), written by
#: the solver at every frame: kinetic, potential, compressional, and the energy the
#: scheme dissipated since the first frame. Over the fluid particles (kind 0; an inlet's
#: particles still inside the nozzle excluded), in J (J m-1, per metre of depth, in 2D).
ENERGY_VARIABLES = ("kinetic_energy", "potential_energy", "compressional_energy",
                    "dissipated_energy")
_PER_DEPTH = " (per metre of depth in 2D)"


def _components(prefix, what, units, notes):
    """The per-frame variables of a vector's components ``prefix`` + x, y, z (z in 3D files
    only); ``notes`` follow a component's name in its meaning. z of the position carries
    axis Z, positive up."""
    return tuple(
        VariableSpec(
            prefix + c, _FRAME, PRECISION, units, f"particle {what} {c}",
            f"{what.capitalize()}, {c} component{notes.get(c, '')}; see STATIC_KINDS.",
            presented_as=what, when=ONLY_3D if c == "z" else ALWAYS, fill_nan=True,
            axis="Z" if prefix + c == "z" else None,
            extra_attrs=(("positive", "up"),) if prefix + c == "z" else (),
        )
        for c in COMPONENTS
    )


VARIABLES = (
    VariableSpec(
        "trajectory", _PER_PARTICLE, "int64", None, "particle id",
        "Particle id (stable for the whole run); one trajectory per particle.",
        presented_as="particle", extra_attrs=(("cf_role", "trajectory_id"),),
    ),
    VariableSpec(
        "time", _FRAME, "float64", TIME_UNITS, "simulated time",
        "Simulated time of the frame in seconds since the start of the run, a duration "
        "(plain xarray reads floats, not dates; see Time). NaN where the particle does not "
        "exist. Compact layout: time(obs), one per frame.",
        presented_as="time", fill_nan=True,
    ),
    *_components("", "position", "m", {
        "y": " (the vertical in 2D scenes with gravity along -y)", "z": " (3D files only)"}),
    *_components("v", "velocity", "m s-1", {"z": " (3D files only)"}),
    VariableSpec(
        "density", _FRAME, PRECISION, "kg m-3", "particle density",
        "SPH density of the particle.", presented_as="density", fill_nan=True,
    ),
    VariableSpec(
        "pressure", _FRAME, PRECISION, "Pa", "particle pressure",
        "Pressure from the equation of state (Tait, plus background pressure).",
        presented_as="pressure", fill_nan=True,
    ),
    VariableSpec(
        "mass", _PER_PARTICLE, PRECISION, "kg", "particle mass",
        "Particle mass, constant over the run. In 2D it is a mass per unit depth.",
        presented_as="mass", units_2d="kg m-1",
    ),
    VariableSpec(
        "kind", _PER_PARTICLE, "int8", None, "particle kind",
        "Particle kind, a flag: 0 fluid, 1 boundary, 2 tracer.",
        presented_as="kind",
        extra_attrs=(("flag_values", KIND_VALUES), ("flag_meanings", " ".join(KIND_NAMES))),
    ),
    VariableSpec(
        "parent", _PER_PARTICLE, "int64", None, "parent particle id",
        f"Id of the particle this one was born from; {NO_PARENT} for none. "
        "Only in files whose writer was given parents.",
        presented_as="parent", when=ONLY_WITH_PARENT,
    ),
) + tuple(
    VariableSpec(
        name, _SERIES, "float64", "J", long_name + _PER_DEPTH, meaning, presented_as=name,
        when=ONLY_WITH_ENERGY, units_2d="J m-1", fill_nan=True,
    )
    for name, (long_name, meaning) in zip(ENERGY_VARIABLES, (
        ("fluid kinetic energy",
         "Kinetic energy of the fluid, sum of 1/2 m |v|^2 over the fluid particles."),
        ("fluid gravitational potential energy",
         "Gravitational potential energy of the fluid, -sum of m g . x over the fluid "
         "particles (origin of the scene's coordinates); 0 without gravity."),
        ("fluid compressional (elastic) energy",
         "Elastic energy of the weakly compressible fluid, sum of m e(rho) over the fluid "
         "particles, e the specific internal energy of the equation of state "
         "(de = p / rho^2 drho, e(rho0) = 0; with clamp_negative_pressure, the clamped p)."),
        ("fluid energy dissipated since the first frame",
         "E(first frame) - E(t), E the sum of the kinetic, potential and compressional "
         "energy: what the scheme (viscosity, shifting, ...) dissipated so far; negative "
         "where energy was gained (an inlet's fluid, energy errors of the time stepping)."),
    ))
)

VARIABLES_BY_NAME = {spec.name: spec for spec in VARIABLES}

#: On-disk names of the per-frame position and velocity components, by dimension.
POSITION_VARIABLES = {2: ("x", "y"), 3: ("x", "y", "z")}
VELOCITY_VARIABLES = {2: ("vx", "vy"), 3: ("vx", "vy", "vz")}
#: Per-frame variables of fields, stored at the output precision (``output_precision``);
#: positions stay at the run's precision.
FIELD_VARIABLES = ("vx", "vy", "vz", "density", "pressure")


@dataclass(frozen=True)
class PresentedSpec(_Described):
    """One variable (or coordinate) of the xarray Dataset that open_history returns.

    Attributes
    ----------
    name, dims, dtype, units, long_name, meaning, when, units_2d
        As for :class:`VariableSpec`, but for the in-memory Dataset.
    sources : tuple of str
        On-disk variables it is built from.
    """

    sources: tuple
    when: str = ALWAYS
    units_2d: str | None = None


PRESENTED = (
    PresentedSpec(
        "time", (TIME_DIM,), "float64", "s", "simulated time",
        "Coordinate: simulated seconds since the start of the run, one per frame "
        "(the frame time, taken over the particles that exist in that frame).",
        sources=("time",),
    ),
    PresentedSpec(
        "particle", (PARTICLE_DIM,), "int64", None, "particle id",
        "Coordinate: the particle ids.", sources=("trajectory",),
    ),
    PresentedSpec(
        "space", (SPACE_DIM,), "str", None, "spatial component",
        'Coordinate: component labels "x", "y"[, "z"].', sources=(),
    ),
    PresentedSpec(
        "position", (TIME_DIM, PARTICLE_DIM, SPACE_DIM), PRECISION, "m", "particle position",
        "Position; NaN where the particle does not exist.", sources=("x", "y", "z"),
    ),
    PresentedSpec(
        "velocity", (TIME_DIM, PARTICLE_DIM, SPACE_DIM), PRECISION, "m s-1",
        "particle velocity", "Velocity; NaN where the particle does not exist.",
        sources=("vx", "vy", "vz"),
    ),
    PresentedSpec(
        "density", (TIME_DIM, PARTICLE_DIM), PRECISION, "kg m-3", "particle density",
        "SPH density; NaN where the particle does not exist.", sources=("density",),
    ),
    PresentedSpec(
        "pressure", (TIME_DIM, PARTICLE_DIM), PRECISION, "Pa", "particle pressure",
        "Pressure; NaN where the particle does not exist.", sources=("pressure",),
    ),
    PresentedSpec(
        "mass", (PARTICLE_DIM,), PRECISION, "kg", "particle mass",
        "Particle mass (per unit depth in 2D).", sources=("mass",), units_2d="kg m-1",
    ),
    PresentedSpec(
        "kind", (PARTICLE_DIM,), "int8", None, "particle kind",
        "Particle kind flag (flag_values / flag_meanings kept).", sources=("kind",),
    ),
    PresentedSpec(
        "parent", (PARTICLE_DIM,), "int64", None, "parent particle id",
        f"Parent particle id, {NO_PARENT} for none; only when the file has it.",
        sources=("parent",), when=ONLY_WITH_PARENT,
    ),
) + tuple(
    PresentedSpec(
        name, (TIME_DIM,), "float64", VARIABLES_BY_NAME[name].units,
        VARIABLES_BY_NAME[name].long_name,
        VARIABLES_BY_NAME[name].meaning.split(",")[0].split(":")[0]
        + "; only when the file has it (NaN in a frame whose writer did not record it).",
        sources=(name,), when=ONLY_WITH_ENERGY, units_2d="J m-1",
    )
    for name in ENERGY_VARIABLES
)

PRESENTED_BY_NAME = {spec.name: spec for spec in PRESENTED}


@dataclass(frozen=True)
class AttributeSpec:
    """One global attribute.

    Attributes
    ----------
    name : str
        Attribute name.
    type : str
        What is stored: ``"str"``, ``"int"``, ``"float"``, ``"int array"``, ``"float array"``.
    units : str or None
        Units of the value (netCDF global attributes cannot carry units: they live here
        and in data_schema.md).
    meaning : str
        A sentence for the documentation.
    required : bool
        Whether open_history refuses a file without it.
    scene_key : str or None
        The scene key whose value it records, dotted as in an override (``fluid.c_s``;
        :mod:`solver.scene.keys`), :data:`EVERY_SCENE_KEY` for the whole scene, None for
        none. The solver derives the attribute from it (:mod:`solver.run_attributes`).
    """

    name: str
    type: str
    units: str | None
    meaning: str
    required: bool = True
    scene_key: str | None = None


#: ``scene_key`` of the attribute that records every scene key (``scene_full_toml``).
EVERY_SCENE_KEY = "*"


def _scene(name, key, type_, units, meaning):
    """An attribute that records scene key ``key`` (optional: older and other codes'
    files lack it)."""
    return AttributeSpec(name, type_, units, meaning, required=False, scene_key=key)


# Written by the writer itself (CF identity and provenance).
CF_ATTRIBUTES = (
    AttributeSpec("Conventions", "str", None, f'"{CONVENTIONS}".'),
    AttributeSpec("featureType", "str", None, f'"{FEATURE_TYPE}" (CF discrete sampling geometry).'),
    AttributeSpec("title", "str", None, "Human-readable title."),
    AttributeSpec("source", "str", None, "The program that wrote the file, with its version."),
    AttributeSpec("history", "str", None, "Creation time stamp and program."),
    AttributeSpec(
        "static_kinds", "int array", None,
        "Compact layout: kinds whose position and velocity are stored in frame 0 only (the "
        "fill value in later frames); absent: none (always absent in the frames layout).",
        required=False,
    ),
)

#: The keys of the scene's optional tables, each recorded as the attribute
#: ``<table>_<key>``: (table, key, type, units, meaning).
_OPTIONAL_TABLE_KEYS = (
    ("inlet", "centre", "float array", "m", "centre of the nozzle exit"),
    ("inlet", "direction", "float array", "1", "the jet's unit direction"),
    ("inlet", "diameter", "float", "m", "nozzle diameter (3D) or slot width (2D)"),
    ("inlet", "speed", "float", "m s-1", "jet speed"),
    ("inlet", "close_level", "float", "m", "fill level that closes it; absent: none"),
    ("inlet", "close_time", "float", "s", "time that closes it; absent: none"),
    ("tracers", "radius", "float", "m", "radius of the marked region around the core"),
    ("tracers", "start", "float", "s", "time the tracers were seeded"),
    ("tracers", "core", "float array", "m", "the core point; absent: the core is a particle"),
    ("tracers", "core_particle", "int", None, "the core particle's id; absent: a point"),
)
_OPTIONAL_TABLES = {"inlet": "an [inlet]", "tracers": "[tracers]"}

# Physical and numerical parameters of the run, given to the writer in ``attrs``. Those
# with a ``scene_key`` record the scene: every key of a top-level value or a table has its
# own attribute, and ``scene_full_toml`` holds them all (the arrays of tables too).
PARAMETER_ATTRIBUTES = (
    AttributeSpec("scene", "str", None, "Scene name."),
    AttributeSpec("kernel", "str", None, 'SPH kernel: "wendland_c2" or "cubic_spline".',
                  scene_key="kernel"),
    AttributeSpec("dimension", "int", "1", "Spatial dimension, 2 or 3.", scene_key="dimension"),
    AttributeSpec("spacing", "float", "m", "Initial particle spacing dx.", scene_key="spacing"),
    AttributeSpec("smoothing_length", "float", "m", "Smoothing length h (support radius 2 h)."),
    AttributeSpec("neighbours", "float", "1", "Target neighbour count used to choose h.",
                  scene_key="neighbours"),
    AttributeSpec("rho0", "float", "kg m-3", "Reference density of the fluid.",
                  scene_key="fluid.rho0"),
    AttributeSpec("c_s", "float", "m s-1", "Numerical speed of sound.", scene_key="fluid.c_s"),
    AttributeSpec("gamma", "float", "1", "Tait equation-of-state exponent.",
                  scene_key="fluid.gamma"),
    AttributeSpec("alpha", "float", "1", "Artificial viscosity coefficient alpha.",
                  scene_key="numerics.alpha"),
    AttributeSpec("beta", "float", "1", "Artificial viscosity coefficient beta.",
                  scene_key="numerics.beta"),
    AttributeSpec("xsph_eps", "float", "1", "XSPH velocity-smoothing coefficient.",
                  scene_key="numerics.xsph_eps"),
    _scene("shifting", "numerics.shifting", "float", "1",
           "Particle-shifting coefficient A (0: no shifting); absent in files from elsewhere."),
    AttributeSpec(
        "kernel_gradient_moment", "float", "1",
        "Lattice moment M the solver divided dW/dr by (1: none); absent in files from elsewhere.",
        required=False,
    ),
    AttributeSpec("viscosity", "float", "m2 s-1", "Kinematic viscosity (0: no laminar term).",
                  scene_key="fluid.viscosity"),
    AttributeSpec("background_pressure", "float", "Pa", "Background pressure added to Tait.",
                  scene_key="fluid.background_pressure"),
    AttributeSpec("clamp_negative_pressure", "int", None,
                  "1 if negative pressures are clamped to 0, else 0.",
                  scene_key="fluid.clamp_negative_pressure"),
    _scene("gravity", "gravity.g", "float array", "m s-2",
           "Gravity vector (length dimension); absent when the scene has no gravity."),
    _scene("gravity_ramp_time", "numerics.gravity_ramp_time", "float", "s",
           "Time over which gravity grew smoothly from 0 to gravity at the start (0: full "
           "from t = 0); absent in files from elsewhere, and without gravity in files written "
           "before 2026-12-25."),
    AttributeSpec("periodic", "int array", None, "Per axis: 1 if periodic, else 0.",
                  scene_key="domain.periodic"),
    AttributeSpec("domain_lower", "float array", "m", "Lower corner of the domain.",
                  scene_key="domain.lower"),
    AttributeSpec("domain_upper", "float array", "m", "Upper corner of the domain.",
                  scene_key="domain.upper"),
    AttributeSpec("precision", "str", None, 'Floating-point precision: "float32" or "float64".',
                  scene_key="numerics.precision"),
    _scene("output_precision", "output.precision", "str", None,
           'Precision of the stored fields (velocity, density, pressure): "float32" or '
           '"float64" (float32 when numerics.precision or output.precision is); absent: '
           "precision."),
    AttributeSpec(
        "dt_mode", "str", None, 'Time-step mode ("fixed" or "adaptive"), when the solver gives it.',
        required=False,
    ),
    # Added 2026-12-25, so that every scene key is recorded (absent from older files).
    _scene("description", "description", "str", None, "The scene's one-line description."),
    _scene("end_time", "end_time", "float", "s",
           "Simulated time the run was to reach (a resumed run's, after --resume)."),
    _scene("output_interval", "output_interval", "float", "s", "Time between output frames."),
    _scene("cfl", "numerics.cfl", "float", "1", "CFL factor of the adaptive time step."),
    _scene("force_factor", "numerics.force_factor", "float", "1",
           "Force factor of the adaptive time step."),
    _scene("viscous_factor", "numerics.viscous_factor", "float", "1",
           "Viscous factor of the adaptive time step."),
    _scene("dt", "numerics.dt", "float", "s", "Fixed time step; absent: adaptive (dt_mode)."),
    _scene("scheme", "numerics.scheme", "str", None,
           'Discretisation: "paper", "delta" or "corrected" (solver.scene.Numerics).'),
    _scene("max_steps", "numerics.max_steps", "int", "1",
           "Cap on the number of steps; 0: none (a resumed run's, after --resume)."),
    _scene("max_density_deviation", "numerics.max_density_deviation", "float", "1",
           "Largest rho/rho0 - 1 at a frame before the run stops (also 1 - rho/rho0 where "
           "the scheme carries its density); 0 or inf: no check."),
    _scene("output_layout", "output.layout", "str", None,
           'The history layout the scene asked for: "compact" or "frames" (Layouts).'),
    *(_scene(f"{table}_{key}", f"{table}.{key}", type_, units,
             f"Scenes with {_OPTIONAL_TABLES[table]}: {meaning}.")
      for table, key, type_, units, meaning in _OPTIONAL_TABLE_KEYS),
    AttributeSpec("code_version", "str", None, "Version of the solver that wrote the file."),
    AttributeSpec("scene_toml", "str", None, "Scene TOML text after overrides (provenance)."),
    _scene("scene_full_toml", EVERY_SCENE_KEY, "str", None,
           "The scene as TOML with every key, defaults filled in (the arrays of tables "
           "[[block]] and [[wall]] are recorded here only); solver.scene.scene_from_toml "
           "reads it back to the scene the run used."),
    # The state a resumed run (python -m solver run --resume) continues from, besides the
    # last frame: updated with every frame.
    AttributeSpec("resume_step", "int", "1", "Steps taken up to the last frame (solver "
                  "--resume).", required=False),
    AttributeSpec("resume_vmax", "float", "m s-1", "Largest fluid speed of the step before "
                  "the last frame, which chooses the next dt (solver --resume).", required=False),
    AttributeSpec("resume_amax", "float", "m s-2", "Largest fluid acceleration of the step "
                  "before the last frame, which chooses the next dt (solver --resume).",
                  required=False),
    AttributeSpec("resume_time", "float", "s", "Simulated time of the frame the resume_* "
                  "state belongs to: the last complete frame's (solver --resume).",
                  required=False),
    AttributeSpec("resume_version", "int", None, "What the frames record of the run's "
                  "state: 2, all of it (canonical storage order at every frame); absent: "
                  "older files, which --resume refuses (solver.resume.STATE_VERSION).",
                  required=False),
    AttributeSpec("resume_inlet", "float array", None, "Scenes with an [inlet]: [layers "
                  "injected so far, time it closed in s (NaN while open)] at the last frame "
                  "(solver --resume).", required=False),
    AttributeSpec("resume_inlet_nozzle", "int array", None, "With resume_inlet: the ids "
                  "of the inlet particles still inside the nozzle at the last frame, as flat "
                  "[start, stop) pairs; [0, 0] for none (solver --resume).", required=False),
)

ATTRIBUTES = CF_ATTRIBUTES + PARAMETER_ATTRIBUTES
ATTRIBUTES_BY_NAME = {spec.name: spec for spec in ATTRIBUTES}

#: Parameter attributes the solver must give (and the reader requires).
REQUIRED_ATTRIBUTES = tuple(spec.name for spec in PARAMETER_ATTRIBUTES if spec.required)
#: Every global attribute the reader requires: the CF ones and the required parameters.
REQUIRED_FILE_ATTRIBUTES = tuple(spec.name for spec in ATTRIBUTES if spec.required)
#: Parameter attributes that may be absent (gravity: a scene without gravity).
OPTIONAL_ATTRIBUTES = tuple(spec.name for spec in PARAMETER_ATTRIBUTES if not spec.required)


def variables_for(dimension, has_parent=False, has_energy=False):
    """On-disk variables a file of this dimension has, in schema order.

    Parameters
    ----------
    dimension : int
        2 or 3.
    has_parent : bool
        Whether the file has the ``parent`` variable.
    has_energy : bool
        Whether the file has the energy budget (:data:`ENERGY_VARIABLES`).

    Returns
    -------
    tuple of VariableSpec
    """
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
    return tuple(spec for spec in VARIABLES
                 if spec.present_in(dimension, has_parent, has_energy))
