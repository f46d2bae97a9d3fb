"""Scenes: small declarative TOML files read into typed, validated objects.

A scene says *what* to simulate: the fluid, the numerical parameters, gravity, the domain,
the blocks of fluid and the walls. :func:`load_scene` reads one (a bundled scene by name, or
any ``.toml`` file), applies command-line style overrides and checks everything before a
single particle is made, so that a mistake is reported with the file, the dotted key, the
bad value and what was expected, instead of surfacing as a NaN a thousand steps later.

The TOML layout (all quantities SI)::

    description = "..."          # optional, one line
    dimension = 2                # required: 2 or 3
    spacing = 0.02               # required: initial particle spacing dx [m]
    neighbours = 18              # optional: target neighbour count (default 18 in 2D, 55 in 3D)
    kernel = "wendland_c2"       # optional: "wendland_c2" | "cubic_spline"
    end_time = 1.0               # required [s]
    output_interval = 0.05       # required [s]

    [fluid]                      # required (c_s has no default)
    rho0 = 1000.0                # reference density [kg/m^3]
    c_s = 31.3                   # required: speed of sound of the Tait EOS [m/s]
    gamma = 7.0
    viscosity = 0.0              # kinematic viscosity nu [m^2/s]; 0: no laminar term
    background_pressure = 0.0    # [Pa], added to the Tait pressure
    clamp_negative_pressure = false

    [numerics]                   # optional, every key has a default
    alpha = 0.3                  # Monaghan artificial viscosity
    beta = 0.0
    xsph_eps = 0.5               # XSPH (eq. 26)
    shifting = 0.0               # particle shifting coefficient A (0: off; no free surface)
    cfl = 0.25
    force_factor = 0.25
    viscous_factor = 0.125
    dt = 1e-4                    # optional fixed time step [s]; absent: adaptive
    precision = "float64"        # "float64" | "float32"
    max_steps = 100000           # optional cap on the number of steps (without it, a run
                                 # needing > 1e8 steps is refused: solver.preflight)
    max_density_deviation = 0.25  # stop when rho/rho0 - 1 > this at a frame (0 or inf: off)

    [output]                     # optional: how the history stores its fields
    precision = "float64"        # "float64" (the run's precision, no loss) | "float32"
                                 # (velocity, density, pressure; positions keep the run's)
    layout = "frames"            # "frames" (every value, every frame) | "compact" (time
                                 # once per frame, walls' position/velocity in frame 0)

    [gravity]                    # optional; absent: no gravity
    g = [0.0, -9.81]             # [m/s^2], one component per dimension

    [domain]                     # required
    lower = [-0.3, -0.3]         # [m]
    upper = [1.3, 1.0]
    periodic = [false, false]    # optional, default all false

    [[block]]                    # one or more blocks of fluid
    lower = [0.0, 0.0]
    upper = [1.0, 0.5]
    velocity = [0.0, 0.0]        # optional, default zero
    velocity_field = "uniform"   # "uniform" | "taylor_green"
    amplitude = 1.0              # U of the Taylor-Green field
    pressure = "zero"            # "zero" | "hydrostatic" | "taylor_green"

    [[wall]]                     # zero or more box walls
    lower = [0.0, 0.0]           # the inner faces (fluid side) of the box
    upper = [1.0, 0.8]
    layers = 3
    faces = ["-x", "+x", "-y"]   # optional, default all faces of the dimension

    [inlet]                      # optional: a jet (solver.inlet)
    centre = [0.5, 0.7]          # centre of the nozzle exit [m]
    direction = [0.0, -1.0]      # jet direction (normalised)
    diameter = 0.1               # nozzle diameter (3D) or slot width (2D) [m]
    speed = 1.0                  # jet speed [m/s]
    close_level = 0.4            # closes at this fill level [m] ... or:
    # close_time = 2.0           # ... at this time [s] (neither: open to the end)

    [tracers]                    # optional: passive tracers (solver.tracers)
    radius = 0.05                # fluid particles within this radius of the core get one
    start = 1.0                  # ... tracer child each, at this time [s]
    core = [0.5, 0.2]            # the core: a point ... or:
    # core_particle = 1234       # ... a particle id (exactly one of the two)

Overrides are dotted keys, e.g. ``spacing``, ``fluid.c_s``, ``numerics.alpha``,
``gravity.g``, ``block.0.upper`` (``block[0].upper`` also works); see :func:`load_scene`
and :func:`parse_override`.

One concern per module: :mod:`~solver.scene.model` (the dataclasses; each key, its
expected value and its check stated once, on its field), :mod:`~solver.scene.keys` (the
key table derived from them), :mod:`~solver.scene.values` (each key's type and range),
:mod:`~solver.scene.checks` (checks across keys), :mod:`~solver.scene.build` (data ->
Scene), :mod:`~solver.scene.errors` (the messages), :mod:`~solver.scene.overrides`,
:mod:`~solver.scene.toml_format` (TOML text) and :mod:`~solver.scene.toml_io` (files,
bundled scenes, :func:`load_scene`).
"""

from .model import (
    FACE_NAMES,
    KERNEL_NAMES,
    PRECISIONS,
    PRESSURE_FIELDS,
    VELOCITY_FIELDS,
    Block,
    Domain,
    Fluid,
    Gravity,
    Inlet,
    Numerics,
    Output,
    Scene,
    SceneError,
    Tracers,
    Wall,
    lattice_count,
)
from .overrides import parse_override
from .toml_io import list_scenes, load_scene, scene_from_toml

__all__ = [
    "FACE_NAMES",
    "KERNEL_NAMES",
    "PRECISIONS",
    "PRESSURE_FIELDS",
    "VELOCITY_FIELDS",
    "Block",
    "Domain",
    "Fluid",
    "Gravity",
    "Inlet",
    "Numerics",
    "Output",
    "Scene",
    "SceneError",
    "Tracers",
    "Wall",
    "lattice_count",
    "list_scenes",
    "load_scene",
    "parse_override",
    "scene_from_toml",
]
