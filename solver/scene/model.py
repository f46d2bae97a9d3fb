"""The scene model: typed, frozen dataclasses, each field stating its TOML key once.

A field that is a scene key carries its :class:`KeyRule` (what the error messages say is
expected, the range check, the choices) in its dataclass metadata (:func:`key`); its type
and whether it is required follow from the annotation and the default.
:mod:`solver.scene.keys` derives the table of every valid key from these classes, so a key
is added, renamed or documented here and nowhere else: the documentation's scene key
reference (docs/_ext/scene_reference.py) and a history's record of the scene
(:mod:`solver.run_attributes`) are derived from that table too. A new key of the top level
or of a table also needs the attribute that records it, one entry with its ``scene_key``
in :data:`solver.core.schema.PARAMETER_ATTRIBUTES` and its row in data_schema.md
(tests/solver_tests/test_schema_doc.py fails until both exist).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from solver.core.kernels import SOLVER_KERNELS, smoothing_length
from solver.core.schema import LAYOUTS

KERNEL_NAMES = SOLVER_KERNELS
VELOCITY_FIELDS = ("uniform", "taylor_green")
PRESSURE_FIELDS = ("zero", "hydrostatic", "taylor_green")
PRECISIONS = ("float64", "float32")
#: Discretisations of numerics.scheme (:mod:`solver.integrator`; each one: :class:`Numerics`).
SCHEMES = ("paper", "delta", "corrected")
FACE_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")
AXES = "xyz"

#: Relative tolerance (in units of the spacing) for geometric comparisons and lattice counts,
#: so that an extent of 1.0 at spacing 0.02 (50.000000000000004 spacings) holds 50 particles.
TOL = 1e-6

#: The dataclass metadata entry that makes a field a scene key.
SCENE_KEY = "scene_key"


class SceneError(ValueError):
    """A scene file or override that cannot describe a valid simulation."""


def lattice_count(extent: float, spacing: float) -> int:
    """Number of lattice sites ``lower + (i + 0.5) * spacing`` that fit in ``extent``.

    A site fits when its cell ``[i*dx, (i+1)*dx]`` lies inside the extent, up to a relative
    tolerance of 1e-6 spacings that absorbs round-off in ``extent / spacing``.
    """
    return max(0, math.floor(extent / spacing + TOL))


def faces_of(dimension: int) -> tuple[str, ...]:
    """The wall faces of a dimension: ``-x, +x, -y, +y`` (and ``-z, +z`` in 3D)."""
    return FACE_NAMES[: 2 * dimension]


# --------------------------------------------------------------------------- key rules


@dataclass(frozen=True)
class KeyRule:
    """What a field's TOML key accepts, beyond its type.

    ``expected`` is the phrase of the error messages, for wrong types and out-of-range
    values alike (for a table or an array of tables: what a missing one should be).
    ``required`` None means: required exactly when the field has no default. ``toml_name``
    is the key when it differs from the field's name (``[[block]]`` for ``blocks``);
    ``table`` is the dataclass that declares a table's keys when the field stores something
    else (``[gravity]`` stores its ``g`` itself), ``unwrap`` that key. ``hint`` follows
    "a table [name]" when a table is mistyped. ``meaning`` says what the key is, where
    ``expected`` does not (in its closing parenthesis): :attr:`solver.scene.keys.Key.meaning`.
    """

    expected: str = ""
    check: Callable[[Any], bool] | None = None
    choices: tuple[str, ...] = ()
    required: bool | None = None
    toml_name: str | None = None
    table: type | None = None
    unwrap: str | None = None
    hint: str = ""
    infinite: bool = False  # a number key that also accepts inf (every other one is finite)
    meaning: str = ""


def key(expected: str, check=None, *, choices=(), required=None, infinite=False, meaning="",
        **field_options) -> Any:
    """A dataclass field that is a scene value key (``field_options`` go to :func:`field`)."""
    rule = KeyRule(expected, check, tuple(choices), required, infinite=infinite, meaning=meaning)
    return field(metadata={SCENE_KEY: rule}, **field_options)


def section(expected: str = "", *, required=None, toml_name=None, table=None, unwrap=None,
            hint="") -> dict:
    """The metadata that makes a field a ``[table]`` or ``[[array]]`` of the scene, for
    ``field(metadata=section(...))``."""
    return {SCENE_KEY: KeyRule(expected, None, (), required, toml_name, table, unwrap, hint)}


def choice(choices: tuple[str, ...], what: str, default: str, meaning: str) -> Any:
    """A key whose value is one of ``choices``; ``what`` names it in messages."""
    listed = ", ".join(repr(c) for c in choices)
    return key(f"{what}: one of {listed}", choices=choices, default=default, meaning=meaning)


def positive(v) -> bool:
    return v > 0


def non_negative(v) -> bool:
    return v >= 0


def _vector(what: str) -> str:
    return f"a list of one number per dimension ({what})"


# --------------------------------------------------------------------------- scene objects


@dataclass(frozen=True, kw_only=True)
class Fluid:
    """The fluid and its Tait equation of state (eq. 25; docs/method.md §1)."""

    rho0: float = key("a number > 0 (reference density [kg/m^3])", positive, default=1000.0)
    c_s: float = key("a number > 0 (speed of sound [m/s])", positive)
    gamma: float = key("a number > 0 (Tait exponent)", positive, default=7.0)
    viscosity: float = key("a number >= 0 (kinematic viscosity [m^2/s])", non_negative,
                           default=0.0)
    background_pressure: float = key("a number (background pressure [Pa])", default=0.0)
    clamp_negative_pressure: bool = key("true or false", default=False,
                                        meaning="negative pressures clamped to 0")


@dataclass(frozen=True, kw_only=True)
class Numerics:
    """Artificial viscosity, XSPH (eq. 26), time-step control, precision and the guards of a
    run.

    ``max_steps`` caps the number of steps (the run stops there, its history valid);
    without it a run estimated to need more than
    :data:`solver.preflight.MAX_STEPS_WITHOUT_CAP` steps is refused before it starts.
    ``max_density_deviation`` stops the run (:class:`solver.SimulationError`, the history
    ending at the last good frame) when, at an output frame, some fluid particle is
    compressed beyond ``rho/rho0 - 1 > max_density_deviation`` (docs/method.md §1: weak
    compressibility; under summation density only compression counts, because it drops at
    a free surface without any error; the schemes that carry their density also stop on
    ``1 - rho/rho0 > max_density_deviation``); 0 or ``inf`` switches the check off. The
    default, 0.25, lets through the local spikes of an impact (15 % where the bundled dam
    break's surge hits the far wall at c_s = 10 sqrt(2 g H)) and stops a c_s far too small
    (66 % at once for the dam break at c_s = 2 m/s, Mach 7). A run also warns once when
    ``|v|max > c_s / 10`` (Mach 0.1). ``scheme`` selects the discretisation
    (:mod:`solver.integrator`): ``"paper"`` (summation density, Monaghan viscosity and
    XSPH, docs/method.md §1), ``"delta"`` (continuity density with delta-SPH density
    diffusion) or ``"corrected"`` (kernel-gradient-corrected operators with
    Taylor-corrected shifting).
    ``cfl``, ``force_factor`` and ``viscous_factor`` scale the three limits of the adaptive
    time step (docs/method.md §1, "Time step"): ``cfl`` = ``force_factor`` = 0.5, the largest
    of the speed-accuracy ladder (0.25-0.5, benchmarks/speed_accuracy_timestep.py) at which
    the dam break's front and column height against Martin & Moyce and Taylor-Green's decay
    stay at the errors of 0.25 under every scheme, in half the steps (0.25 until 2026-12).
    ``gravity_ramp_time`` > 0 switches gravity on smoothly, ``g (1 - cos(pi t / t_r)) / 2``
    for ``t < t_r``, from water at rest and uncompressed (docs/method.md §1, "Starting
    still water"); its blocks then start at ``pressure = "zero"``.
    """

    alpha: float = key("a number >= 0 (artificial viscosity alpha)", non_negative, default=0.3)
    beta: float = key("a number >= 0 (artificial viscosity beta)", non_negative, default=0.0)
    xsph_eps: float = key("a number >= 0 (XSPH epsilon)", non_negative, default=0.5)
    shifting: float = key("a number >= 0 (particle shifting coefficient A)", non_negative,
                          default=0.0)
    cfl: float = key("a number in (0, 1] (CFL factor)", lambda v: 0 < v <= 1, default=0.5)
    force_factor: float = key("a number > 0 (force time-step factor)", positive, default=0.5)
    viscous_factor: float = key("a number > 0 (viscous time-step factor)", positive,
                                default=0.125)
    dt: float | None = key("a number > 0 (fixed time step [s])", positive, default=None)
    precision: str = choice(PRECISIONS, "a precision", "float64",
                            "floating-point precision of the run")
    scheme: str = choice(SCHEMES, "a scheme", "paper", "the discretisation (above)")
    max_steps: int | None = key("an integer >= 1 (step cap)", lambda v: v >= 1, default=None)
    max_density_deviation: float = key(
        "a number >= 0 (largest fluid compression rho/rho0 - 1; 0 or inf: no check)",
        non_negative, default=0.25, infinite=True)
    gravity_ramp_time: float = key(
        "a number >= 0 (time over which gravity grows from 0 to g [s]; 0: full from t = 0)",
        non_negative, default=0.0)


@dataclass(frozen=True, kw_only=True)
class Output:
    """How the history stores its fields (data_schema.md, *Storage*).

    ``precision = "float32"`` stores velocity, density and pressure as float32 (positions,
    masses and times keep the run's precision: an absolute position in float32 would
    round to about 1e-7 of the domain's extent, and ``--resume`` restarts from them);
    ``"float64"``, the default, stores them at the run's precision (``numerics.precision``),
    without loss. ``layout = "compact"`` (the default) writes ``time(obs)`` once per frame
    and the walls' position and velocity in frame 0 only; ``"frames"`` every value of every
    frame (for tools that read the raw file, such as ParaView through an XDMF file).
    """

    precision: str = choice(PRECISIONS, "an output precision", "float64",
                            "precision of the stored velocity, density and pressure")
    layout: str = choice(LAYOUTS, "a history layout", "compact", "the history's layout")


@dataclass(frozen=True, kw_only=True)
class Gravity:
    """The ``[gravity]`` table; the scene stores its ``g`` itself (:attr:`Scene.gravity`)."""

    g: tuple[float, ...] = key(_vector("gravity [m/s^2]"))


@dataclass(frozen=True, kw_only=True)
class Domain:
    """The box that holds every particle; ``periodic`` defaults to all False."""

    lower: tuple[float, ...] = key(_vector("lower corner [m]"))
    upper: tuple[float, ...] = key(_vector("upper corner [m]"))
    periodic: tuple[bool, ...] = key("a list of one true/false per dimension", default=(),
                                     meaning="which axes are periodic")

    def __post_init__(self):
        if not self.periodic:
            object.__setattr__(self, "periodic", (False,) * len(self.lower))


@dataclass(frozen=True, kw_only=True)
class Block:
    """A box of fluid, filled by a lattice at ``lower + (i + 0.5) * spacing``."""

    lower: tuple[float, ...] = key(_vector("lower corner [m]"))
    upper: tuple[float, ...] = key(_vector("upper corner [m]"))
    velocity: tuple[float, ...] = key(_vector("velocity [m/s]"), default=())
    velocity_field: str = choice(VELOCITY_FIELDS, "a velocity field", "uniform",
                                 "initial velocity field (taylor_green: the 2D vortex "
                                 "array or, in 3D, Brachet et al.'s 1983 vortex; of "
                                 "amplitude U)")
    amplitude: float = key("a number (velocity amplitude U [m/s])", default=1.0)
    pressure: str = choice(PRESSURE_FIELDS, "an initial pressure", "zero",
                           "initial pressure field")

    def __post_init__(self):
        if not self.velocity:
            object.__setattr__(self, "velocity", (0.0,) * len(self.lower))


@dataclass(frozen=True, kw_only=True)
class Wall:
    """A box wall: ``lower``/``upper`` are the inner faces; particles lie outside them.

    The wall particles never move. Those beyond a face listed in ``moving`` (the whole
    layer behind it, the corners it shares with the neighbouring faces included) carry the
    prescribed ``velocity``, tangential to that face: a flat lid sliding in its own plane
    (the lid-driven cavity). The velocity enters every pair term through ``v_ab`` as the
    fixed walls' zero velocity does (no-slip against the moving face; docs/method.md §1,
    "Walls").
    """

    lower: tuple[float, ...] = key(_vector("inner lower face [m]"))
    upper: tuple[float, ...] = key(_vector("inner upper face [m]"))
    layers: int = key("an integer >= 1 (wall layers)", lambda v: v >= 1, default=3)
    faces: tuple[str, ...] = key("a non-empty list of distinct faces", choices=FACE_NAMES,
                                 default=(), meaning="the faces of the box that are walls")
    moving: tuple[str, ...] | None = key(
        "a non-empty list of distinct faces, each also in faces", choices=FACE_NAMES,
        default=None, meaning="the faces whose particles carry velocity (none: a fixed wall)")
    velocity: tuple[float, ...] = key(
        _vector("velocity of the moving faces' particles, tangential to them [m/s]"),
        default=())

    def __post_init__(self):
        if not self.faces:
            object.__setattr__(self, "faces", faces_of(len(self.lower)))
        if not self.velocity:
            object.__setattr__(self, "velocity", (0.0,) * len(self.lower))


@dataclass(frozen=True, kw_only=True)
class Inlet:
    """A nozzle that injects fluid layer by layer (:mod:`solver.inlet`; docs/method.md §6).

    A circular nozzle of ``diameter`` in 3D, a slot of that width in 2D, its exit plane
    through ``centre`` and normal to ``direction`` (the jet's direction, normalised when the
    scene is read). Fluid leaves it at ``speed``. It closes when the fluid would stand
    ``close_level`` high at rest in the first wall's box (``close_level``: volume over the
    floor area), or at ``close_time``; with neither it stays open to the end of the run.
    """

    centre: tuple[float, ...] = key(_vector("nozzle exit centre [m]"))
    direction: tuple[float, ...] = key(
        "a list of one number per dimension, not all zero (jet direction)",
        lambda v: any(c != 0.0 for c in v))
    diameter: float = key("a number > 0 (nozzle diameter or slot width [m])", positive)
    speed: float = key("a number > 0 (jet speed [m/s])", positive)
    close_level: float | None = key("a number > 0 (fill level that closes the inlet [m])",
                                    positive, default=None)
    close_time: float | None = key("a number > 0 (time that closes the inlet [s])", positive,
                                   default=None)


@dataclass(frozen=True, kw_only=True)
class Tracers:
    """Passive tracers (:mod:`solver.tracers`; docs/method.md §6): at time ``start`` every
    fluid particle within ``radius`` of the core gets one tracer child at its position. The
    core is the point ``core`` or the particle ``core_particle`` (its position at
    ``start``); exactly one of the two is given."""

    radius: float = key("a number > 0 (radius of the marked region [m])", positive)
    start: float = key("a number >= 0 (time the tracers are seeded [s])", non_negative,
                       default=0.0)
    core: tuple[float, ...] | None = key(_vector("core point [m]"), default=None)
    core_particle: int | None = key("an integer >= 0 (core particle id)", non_negative,
                                    default=None)


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A complete, validated scene. Build it with :func:`solver.scene.load_scene`.

    The fields without a key rule (``name``, ``source``, ``toml_text``) are where the scene
    came from, not TOML keys.
    """

    name: str
    description: str = key("a string", default="", meaning="what the scene is, one line")
    dimension: int = key("2 or 3", lambda v: v in (2, 3), meaning="spatial dimension")
    spacing: float = key("a number > 0 (particle spacing [m])", positive)
    # Optional in the file: its default depends on the dimension (DEFAULT_NEIGHBOURS).
    neighbours: float = key("a number in [4, 1000] (target neighbour count)",
                            lambda v: 4 <= v <= 1000, required=False)
    kernel: str = choice(KERNEL_NAMES, "a kernel name", "wendland_c2",
                         "SPH kernel (docs/method.md §1)")
    end_time: float = key("a number > 0 (end time [s])", positive)
    output_interval: float = key("a number > 0 (output interval [s])", positive)
    fluid: Fluid = field(metadata=section())
    numerics: Numerics = field(metadata=section(), default_factory=Numerics)
    gravity: tuple[float, ...] | None = field(
        metadata=section(table=Gravity, unwrap="g", hint=" with key g, e.g. g = [0.0, -9.81]"),
        default=None)
    domain: Domain = field(metadata=section())
    blocks: tuple[Block, ...] = field(
        metadata=section("at least one [[block]] table of fluid", toml_name="block"))
    walls: tuple[Wall, ...] = field(metadata=section(toml_name="wall"), default=())
    inlet: Inlet | None = field(metadata=section(), default=None)
    tracers: Tracers | None = field(metadata=section(), default=None)
    output: Output = field(metadata=section(), default_factory=Output)
    source: str = ""
    toml_text: str = ""

    @property
    def smoothing_length(self) -> float:
        """Smoothing length h [m] from the spacing and the target neighbour count."""
        return smoothing_length(self.spacing, self.neighbours, self.dimension)


def has_default(f: dataclasses.Field) -> bool:
    """Whether a dataclass field has a default (value or factory)."""
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
