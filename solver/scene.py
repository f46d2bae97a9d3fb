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
    max_steps = 100000           # optional cap on the number of steps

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
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from solver.core.kernels import DEFAULT_NEIGHBOURS, KERNEL_IDS, SUPPORT, smoothing_length
from solver.core.neighbours import VERLET_SKIN

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "FACE_NAMES",
    "KERNEL_NAMES",
    "PRECISIONS",
    "PRESSURE_FIELDS",
    "VELOCITY_FIELDS",
    "Block",
    "Domain",
    "Fluid",
    "Numerics",
    "Scene",
    "SceneError",
    "Wall",
    "lattice_count",
    "list_scenes",
    "load_scene",
    "parse_override",
    "scene_from_toml",
]

KERNEL_NAMES = tuple(KERNEL_IDS)
VELOCITY_FIELDS = ("uniform", "taylor_green")
PRESSURE_FIELDS = ("zero", "hydrostatic", "taylor_green")
PRECISIONS = ("float64", "float32")
FACE_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")
_AXES = "xyz"

#: Relative tolerance (in units of the spacing) for geometric comparisons and lattice counts,
#: so that an extent of 1.0 at spacing 0.02 (50.000000000000004 spacings) holds 50 particles.
_TOL = 1e-6


class SceneError(ValueError):
    """A scene file or override that cannot describe a valid simulation."""


def lattice_count(extent: float, spacing: float) -> int:
    """Number of lattice sites ``lower + (i + 0.5) * spacing`` that fit in ``extent``.

    A site fits when its cell ``[i*dx, (i+1)*dx]`` lies inside the extent, up to a relative
    tolerance of 1e-6 spacings that absorbs round-off in ``extent / spacing``.
    """
    return max(0, math.floor(extent / spacing + _TOL))


def _faces_of(dimension: int) -> tuple[str, ...]:
    return FACE_NAMES[: 2 * dimension]


# --------------------------------------------------------------------------- scene objects


@dataclass(frozen=True, kw_only=True)
class Fluid:
    """The fluid and its Tait equation of state (METHOD.md §1, eq. 25)."""

    rho0: float = 1000.0
    c_s: float
    gamma: float = 7.0
    viscosity: float = 0.0
    background_pressure: float = 0.0
    clamp_negative_pressure: bool = False


@dataclass(frozen=True, kw_only=True)
class Numerics:
    """Artificial viscosity, XSPH, time-step control and precision."""

    alpha: float = 0.3
    beta: float = 0.0
    xsph_eps: float = 0.5
    shifting: float = 0.0
    cfl: float = 0.25
    force_factor: float = 0.25
    viscous_factor: float = 0.125
    dt: float | None = None
    precision: str = "float64"
    max_steps: int | None = None


@dataclass(frozen=True, kw_only=True)
class Domain:
    """The box that holds every particle; ``periodic`` defaults to all False."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    periodic: tuple[bool, ...] = ()

    def __post_init__(self):
        if not self.periodic:
            object.__setattr__(self, "periodic", (False,) * len(self.lower))


@dataclass(frozen=True, kw_only=True)
class Block:
    """A box of fluid, filled by a lattice at ``lower + (i + 0.5) * spacing``."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...] = ()
    velocity_field: str = "uniform"
    amplitude: float = 1.0
    pressure: str = "zero"

    def __post_init__(self):
        if not self.velocity:
            object.__setattr__(self, "velocity", (0.0,) * len(self.lower))


@dataclass(frozen=True, kw_only=True)
class Wall:
    """A box wall: ``lower``/``upper`` are the inner faces; particles lie outside them."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    layers: int = 3
    faces: tuple[str, ...] = ()

    def __post_init__(self):
        if not self.faces:
            object.__setattr__(self, "faces", _faces_of(len(self.lower)))


@dataclass(frozen=True, kw_only=True)
class Inlet:
    """A nozzle that injects fluid layer by layer (:mod:`solver.inlet`).

    A circular nozzle of ``diameter`` in 3D, a slot of that width in 2D, its exit plane
    through ``centre`` and normal to ``direction`` (the jet's direction, normalised when the
    scene is read). Fluid leaves it at ``speed``. It closes when the fluid would stand
    ``close_level`` high at rest in the first wall's box (``close_level``: volume over the
    floor area), or at ``close_time``; with neither it stays open to the end of the run.
    """

    centre: tuple[float, ...]
    direction: tuple[float, ...]
    diameter: float
    speed: float
    close_level: float | None = None
    close_time: float | None = None


@dataclass(frozen=True, kw_only=True)
class Tracers:
    """Passive tracers (:mod:`solver.tracers`): at time ``start`` every fluid particle
    within ``radius`` of the core gets one tracer child at its position. The core is the
    point ``core`` or the particle ``core_particle`` (its position at ``start``); exactly
    one of the two is given."""

    radius: float
    start: float = 0.0
    core: tuple[float, ...] | None = None
    core_particle: int | None = None


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A complete, validated scene. Build it with :func:`load_scene`."""

    name: str
    description: str = ""
    dimension: int
    spacing: float
    neighbours: float
    kernel: str = "wendland_c2"
    end_time: float
    output_interval: float
    fluid: Fluid
    numerics: Numerics = field(default_factory=Numerics)
    gravity: tuple[float, ...] | None = None
    domain: Domain
    blocks: tuple[Block, ...]
    walls: tuple[Wall, ...] = ()
    inlet: Inlet | None = None
    tracers: Tracers | None = None
    source: str = ""
    toml_text: str = ""

    @property
    def smoothing_length(self) -> float:
        """Smoothing length h [m] from the spacing and the target neighbour count."""
        return smoothing_length(self.spacing, self.neighbours, self.dimension)


# --------------------------------------------------------------------------- the schema


@dataclass(frozen=True)
class _Field:
    """How one TOML key is read: its type, whether it is required, and its valid range.

    ``kind`` is one of "number", "int", "bool", "str", "choice", "vector" (one number per
    dimension), "bools" (one bool per dimension) or "faces". ``expected`` is the phrase used
    in error messages, for wrong types and out-of-range values alike.
    """

    kind: str
    expected: str
    required: bool = False
    check: Callable[[Any], bool] | None = None
    choices: tuple[str, ...] = ()


def _positive(v):
    return v > 0


def _non_negative(v):
    return v >= 0


def _choice(choices, what):
    listed = ", ".join(repr(c) for c in choices)
    return _Field("choice", f"{what}: one of {listed}", choices=choices)


_TOP = {
    "description": _Field("str", "a string"),
    "dimension": _Field("int", "2 or 3", required=True, check=lambda v: v in (2, 3)),
    "spacing": _Field("number", "a number > 0 (particle spacing [m])", True, _positive),
    "neighbours": _Field(
        "number", "a number in [4, 1000] (target neighbour count)", check=lambda v: 4 <= v <= 1000
    ),
    "kernel": _choice(KERNEL_NAMES, "a kernel name"),
    "end_time": _Field("number", "a number > 0 (end time [s])", True, _positive),
    "output_interval": _Field("number", "a number > 0 (output interval [s])", True, _positive),
}
_FLUID = {
    "rho0": _Field("number", "a number > 0 (reference density [kg/m^3])", check=_positive),
    "c_s": _Field("number", "a number > 0 (speed of sound [m/s])", True, _positive),
    "gamma": _Field("number", "a number > 0 (Tait exponent)", check=_positive),
    "viscosity": _Field(
        "number", "a number >= 0 (kinematic viscosity [m^2/s])", check=_non_negative
    ),
    "background_pressure": _Field("number", "a number (background pressure [Pa])"),
    "clamp_negative_pressure": _Field("bool", "true or false"),
}
_NUMERICS = {
    "alpha": _Field("number", "a number >= 0 (artificial viscosity alpha)", check=_non_negative),
    "beta": _Field("number", "a number >= 0 (artificial viscosity beta)", check=_non_negative),
    "xsph_eps": _Field("number", "a number >= 0 (XSPH epsilon)", check=_non_negative),
    "shifting": _Field("number", "a number >= 0 (particle shifting coefficient A)",
                       check=_non_negative),
    "cfl": _Field("number", "a number in (0, 1] (CFL factor)", check=lambda v: 0 < v <= 1),
    "force_factor": _Field("number", "a number > 0 (force time-step factor)", check=_positive),
    "viscous_factor": _Field("number", "a number > 0 (viscous time-step factor)", check=_positive),
    "dt": _Field("number", "a number > 0 (fixed time step [s])", check=_positive),
    "precision": _choice(PRECISIONS, "a precision"),
    "max_steps": _Field("int", "an integer >= 1 (step cap)", check=lambda v: v >= 1),
}
_GRAVITY = {
    "g": _Field("vector", "a list of one number per dimension (gravity [m/s^2])", True),
}
_DOMAIN = {
    "lower": _Field("vector", "a list of one number per dimension (lower corner [m])", True),
    "upper": _Field("vector", "a list of one number per dimension (upper corner [m])", True),
    "periodic": _Field("bools", "a list of one true/false per dimension"),
}
_BLOCK = {
    "lower": _Field("vector", "a list of one number per dimension (lower corner [m])", True),
    "upper": _Field("vector", "a list of one number per dimension (upper corner [m])", True),
    "velocity": _Field("vector", "a list of one number per dimension (velocity [m/s])"),
    "velocity_field": _choice(VELOCITY_FIELDS, "a velocity field"),
    "amplitude": _Field("number", "a number (velocity amplitude U [m/s])"),
    "pressure": _choice(PRESSURE_FIELDS, "an initial pressure"),
}
_WALL = {
    "lower": _Field("vector", "a list of one number per dimension (inner lower face [m])", True),
    "upper": _Field("vector", "a list of one number per dimension (inner upper face [m])", True),
    "layers": _Field("int", "an integer >= 1 (wall layers)", check=lambda v: v >= 1),
    "faces": _Field("faces", "a non-empty list of distinct faces"),
}
_INLET = {
    "centre": _Field("vector", "a list of one number per dimension (nozzle exit centre [m])",
                     True),
    "direction": _Field("vector", "a list of one number per dimension, not all zero (jet "
                                  "direction)", True, lambda v: any(c != 0.0 for c in v)),
    "diameter": _Field("number", "a number > 0 (nozzle diameter or slot width [m])", True,
                       _positive),
    "speed": _Field("number", "a number > 0 (jet speed [m/s])", True, _positive),
    "close_level": _Field("number", "a number > 0 (fill level that closes the inlet [m])",
                          check=_positive),
    "close_time": _Field("number", "a number > 0 (time that closes the inlet [s])",
                         check=_positive),
}
_TRACERS = {
    "radius": _Field("number", "a number > 0 (radius of the marked region [m])", True,
                     _positive),
    "start": _Field("number", "a number >= 0 (time the tracers are seeded [s])",
                    check=_non_negative),
    "core": _Field("vector", "a list of one number per dimension (core point [m])"),
    "core_particle": _Field("int", "an integer >= 0 (core particle id)", check=_non_negative),
}
_TABLES = {"fluid": _FLUID, "numerics": _NUMERICS, "gravity": _GRAVITY, "domain": _DOMAIN,
           "inlet": _INLET, "tracers": _TRACERS}
_ARRAYS = {"block": _BLOCK, "wall": _WALL}


def _all_keys() -> list[str]:
    """Every valid dotted key, arrays of tables written with index 0 (for suggestions)."""
    keys = list(_TOP) + list(_TABLES) + list(_ARRAYS)
    keys += [f"{t}.{k}" for t, fields in _TABLES.items() for k in fields]
    keys += [f"{t}.0.{k}" for t, fields in _ARRAYS.items() for k in fields]
    return keys


# --------------------------------------------------------------------------- error reporting


@dataclass(frozen=True)
class _Context:
    """Where a scene came from, for error messages: the file and the overridden keys."""

    where: str
    origins: Mapping[str, str] = field(default_factory=dict)

    def _origin(self, key: str) -> str:
        # An override of 'block.0' (or 'block') covers 'block.0.upper', and a check of
        # 'block.0' as a whole concerns an override of 'block.0.upper'.
        parts = key.split(".")
        for n in range(len(parts), 0, -1):
            text = self.origins.get(".".join(parts[:n]))
            if text is not None:
                return f" (set by override '{text}')"
        inner = [t for k, t in self.origins.items() if k.startswith(key + ".")]
        return f" (set by override '{inner[0]}')" if inner else ""

    def invalid(self, key: str, value: Any, expected: str) -> SceneError:
        return SceneError(
            f"{self.where}: invalid value {_show(value)} for '{key}'{self._origin(key)}: "
            f"expected {expected}"
        )

    def problem(self, key: str, message: str) -> SceneError:
        return SceneError(f"{self.where}: '{key}'{self._origin(key)}: {message}")

    def missing(self, key: str, expected: str) -> SceneError:
        return SceneError(f"{self.where}: missing required key '{key}': expected {expected}")

    def unknown(self, key: str, valid: list[str], prefix: str, override: str | None = None):
        where = f"override '{override}' for {self.where}" if override else self.where
        hint = _suggest(key, valid, prefix)
        return SceneError(f"unknown key '{key}' in {where}; {hint}")


def _show(value: Any) -> str:
    """A value as the user would write it in TOML (falls back to repr)."""
    try:
        return _toml_value(value)
    except TypeError:
        return repr(value)


def _suggest(key: str, valid: list[str], prefix: str) -> str:
    """'did you mean ...?' for a misspelled key, looking first in its own table."""
    leaf = key.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(leaf, valid, n=1, cutoff=0.6)
    if close:
        return f"did you mean '{prefix}{close[0]}'?"
    # The right name in the wrong table, e.g. a top-level 'c_s' for 'fluid.c_s'.
    others = _all_keys()
    leaves = {k.rsplit(".", 1)[-1]: k for k in others}
    close = difflib.get_close_matches(leaf, list(leaves), n=1, cutoff=0.8)
    if close:
        return f"did you mean '{leaves[close[0]]}'?"
    listed = ", ".join(f"'{prefix}{k}'" for k in valid)
    return f"valid keys here: {listed}"


# --------------------------------------------------------------------------- reading values


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _convert(key: str, value: Any, fld: _Field, dimension: int, ctx: _Context) -> Any:
    """Check the type and range of one value and return it as the scene object stores it."""
    bad = ctx.invalid(key, value, fld.expected)
    kind = fld.kind
    if kind == "number":
        if not _is_number(value) or not math.isfinite(value):
            raise bad
        out = float(value)
    elif kind == "int":
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            raise bad
        out = int(value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise bad
        out = value
    elif kind == "str":
        if not isinstance(value, str):
            raise bad
        out = value
    elif kind == "choice":
        if value not in fld.choices:
            close = difflib.get_close_matches(str(value), fld.choices, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ctx.invalid(key, value, fld.expected + hint)
        out = value
    elif kind in ("vector", "bools"):
        want = f"{fld.expected}, i.e. {dimension} values for dimension {dimension}"
        if not isinstance(value, (list, tuple)) or len(value) != dimension:
            raise ctx.invalid(key, value, want)
        if kind == "vector":
            if not all(_is_number(v) and math.isfinite(v) for v in value):
                raise ctx.invalid(key, value, want)
            out = tuple(float(v) for v in value)
        else:
            if not all(isinstance(v, bool) for v in value):
                raise ctx.invalid(key, value, want)
            out = tuple(value)
    elif kind == "faces":
        valid = _faces_of(dimension)
        want = f"{fld.expected} out of {', '.join(repr(f) for f in valid)}"
        if (
            not isinstance(value, (list, tuple))
            or not value
            or not all(isinstance(f, str) and f in valid for f in value)
            or len(set(value)) != len(value)
        ):
            raise ctx.invalid(key, value, want)
        out = tuple(value)
    else:  # pragma: no cover - a schema typo
        raise AssertionError(kind)
    if fld.check is not None and not fld.check(out):
        raise bad
    return out


def _read_table(
    table: Mapping, fields: Mapping[str, _Field], prefix: str, dimension: int, ctx: _Context
) -> dict[str, Any]:
    """Read the keys of one table (unknown keys were refused before); defaults are left out,
    so that they live in one place: the dataclass."""
    out = {}
    for name, fld in fields.items():
        key = prefix + name
        if name not in table:
            if fld.required:
                raise ctx.missing(key, fld.expected)
            continue
        out[name] = _convert(key, table[name], fld, dimension, ctx)
    return out


def _check_keys(data: Mapping, ctx: _Context) -> None:
    """Refuse unknown keys and mistyped tables anywhere, before any value is read, so that a
    misspelling is reported as such and not as the 'missing' key it was meant to be."""
    for key, value in data.items():
        if key in _TOP:
            continue
        if key in _TABLES:
            if not isinstance(value, Mapping):
                hint = " with key g, e.g. g = [0.0, -9.81]" if key == "gravity" else ""
                raise ctx.invalid(key, value, f"a table [{key}]{hint}")
            for sub in value:
                if sub not in _TABLES[key]:
                    raise ctx.unknown(f"{key}.{sub}", list(_TABLES[key]), f"{key}.")
        elif key in _ARRAYS:
            if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
                raise ctx.invalid(key, value, f"an array of tables, written [[{key}]]")
            for i, item in enumerate(value):
                for sub in item:
                    if sub not in _ARRAYS[key]:
                        prefix = f"{key}.{i}."
                        raise ctx.unknown(prefix + sub, list(_ARRAYS[key]), prefix)
        else:
            raise ctx.unknown(key, list(_TOP) + list(_TABLES) + list(_ARRAYS), "")


def _build_scene(data: Mapping, *, name: str, source: str, toml_text: str, ctx: _Context) -> Scene:
    """Turn the parsed (and overridden) TOML into a validated :class:`Scene`."""
    _check_keys(data, ctx)
    if "dimension" not in data:
        raise ctx.missing("dimension", _TOP["dimension"].expected)
    # The dimension comes first: the length of every vector depends on it.
    dim = _convert("dimension", data["dimension"], _TOP["dimension"], 0, ctx)
    top = _read_table(data, _TOP, "", dim, ctx)
    top.setdefault("neighbours", float(DEFAULT_NEIGHBOURS[dim]))

    if "fluid" not in data:
        raise ctx.missing("fluid.c_s", _FLUID["c_s"].expected)
    fluid = Fluid(**_read_table(data["fluid"], _FLUID, "fluid.", dim, ctx))
    numerics = Numerics(**_read_table(data.get("numerics", {}), _NUMERICS, "numerics.", dim, ctx))
    gravity = None
    if "gravity" in data:
        gravity = _read_table(data["gravity"], _GRAVITY, "gravity.", dim, ctx)["g"]
    if "domain" not in data:
        raise ctx.missing("domain.lower", _DOMAIN["lower"].expected)
    domain = Domain(**_read_table(data["domain"], _DOMAIN, "domain.", dim, ctx))
    if not data.get("block"):
        raise ctx.missing("block", "at least one [[block]] table of fluid")
    blocks = tuple(
        Block(**_read_table(b, _BLOCK, f"block.{i}.", dim, ctx))
        for i, b in enumerate(data["block"])
    )
    walls = tuple(
        Wall(**_read_table(w, _WALL, f"wall.{i}.", dim, ctx))
        for i, w in enumerate(data.get("wall", []))
    )
    inlet = None
    if "inlet" in data:
        values = _read_table(data["inlet"], _INLET, "inlet.", dim, ctx)
        norm = math.sqrt(sum(c * c for c in values["direction"]))
        values["direction"] = tuple(c / norm for c in values["direction"])
        if "close_level" in values and "close_time" in values:
            raise ctx.problem("inlet", "expected at most one of inlet.close_level (a fill "
                                       "level [m]) and inlet.close_time (a time [s])")
        inlet = Inlet(**values)
    tracers = None
    if "tracers" in data:
        values = _read_table(data["tracers"], _TRACERS, "tracers.", dim, ctx)
        if ("core" in values) == ("core_particle" in values):
            raise ctx.problem("tracers", "expected exactly one of tracers.core (a point) and "
                                         "tracers.core_particle (a particle id)")
        tracers = Tracers(**values)
    scene = Scene(
        name=name,
        inlet=inlet,
        tracers=tracers,
        fluid=fluid,
        numerics=numerics,
        gravity=gravity,
        domain=domain,
        blocks=blocks,
        walls=walls,
        source=source,
        toml_text=toml_text,
        **top,
    )
    _check_geometry(scene, ctx)
    return scene


# --------------------------------------------------------------------------- cross checks


def _check_geometry(scene: Scene, ctx: _Context) -> None:
    """Checks that involve several keys: boxes, blocks against the domain and the walls,
    periodicity, and initial fields that need gravity or a large enough c_s."""
    _check_box("domain", scene.domain, ctx)
    _check_blocks(scene, ctx)
    _check_walls(scene, ctx)
    _check_periodic(scene, ctx)
    _check_inlet(scene, ctx)
    _check_tracers(scene, ctx)


def _check_inlet(scene: Scene, ctx: _Context) -> None:
    """The nozzle inside the domain, wide enough for a particle, and a level it can reach."""
    inlet = scene.inlet
    if inlet is None:
        return
    dom, dx = scene.domain, scene.spacing
    if inlet.diameter < dx:
        raise ctx.problem("inlet.diameter", f"{inlet.diameter!r} is narrower than the spacing "
                                            f"{dx!r}: expected a diameter >= spacing")
    for d in range(scene.dimension):
        if not dom.lower[d] <= inlet.centre[d] <= dom.upper[d]:
            raise ctx.problem("inlet.centre", f"{list(inlet.centre)} lies outside the domain "
                                              f"{list(dom.lower)} .. {list(dom.upper)}")
    if inlet.close_level is not None:
        if not scene.walls or scene.gravity is None:
            raise ctx.problem("inlet.close_level", "a fill level needs a [[wall]] box (the "
                                                   "vessel) and [gravity] (which way is up)")
        if inlet.close_time is None and inlet.close_level > _vessel_height(scene):
            raise ctx.problem("inlet.close_level", f"{inlet.close_level!r} is above the top "
                                                   "of the vessel (the first [[wall]] box)")


def _vessel_height(scene: Scene) -> float:
    """Inner height of the first wall box along gravity (the vessel the inlet fills)."""
    axis = max(range(scene.dimension), key=lambda d: abs(scene.gravity[d]))
    return scene.walls[0].upper[axis] - scene.walls[0].lower[axis]


def _check_tracers(scene: Scene, ctx: _Context) -> None:
    tracers = scene.tracers
    if tracers is None:
        return
    if tracers.start >= scene.end_time:
        raise ctx.problem("tracers.start", f"{tracers.start!r} is not before end_time "
                                           f"{scene.end_time!r}")


def _check_box(key: str, box: Domain | Block | Wall, ctx: _Context) -> None:
    """``lower < upper`` along every axis."""
    for d, (lo, hi) in enumerate(zip(box.lower, box.upper)):
        if not lo < hi:
            raise ctx.problem(
                f"{key}.upper",
                f"upper[{d}] = {hi!r} is not above {key}.lower[{d}] = {lo!r}: "
                f"expected lower < upper along {_AXES[d]}",
            )


def _check_blocks(scene: Scene, ctx: _Context) -> None:
    """Blocks inside the domain, not empty, not overlapping, with initial fields that the
    scene can support."""
    dx, dom = scene.spacing, scene.domain
    tol = _TOL * dx
    no_gravity = scene.gravity is None or not any(scene.gravity)
    for i, b in enumerate(scene.blocks):
        key = f"block.{i}"
        _check_box(key, b, ctx)
        for d, ax in enumerate(_AXES[: scene.dimension]):
            for end, value, outside in (
                ("lower", b.lower[d], b.lower[d] < dom.lower[d] - tol),
                ("upper", b.upper[d], b.upper[d] > dom.upper[d] + tol),
            ):
                if outside:
                    raise ctx.problem(
                        f"{key}.{end}",
                        f"{end}[{d}] = {value!r} lies outside the domain "
                        f"[{dom.lower[d]!r}, {dom.upper[d]!r}] along {ax}: expected the block "
                        "inside domain.lower/upper",
                    )
            if lattice_count(b.upper[d] - b.lower[d], dx) < 1:
                raise ctx.problem(
                    key,
                    f"extent {b.upper[d] - b.lower[d]!r} along {ax} holds no particle at "
                    f"spacing {dx!r}: expected an extent >= spacing",
                )
        for j in range(i):
            if _overlap(b.lower, b.upper, scene.blocks[j].lower, scene.blocks[j].upper, tol):
                raise ctx.problem(key, f"overlaps block.{j}: expected blocks that do not overlap")
        if b.pressure == "hydrostatic" and no_gravity:
            raise ctx.problem(
                f"{key}.pressure",
                "'hydrostatic' needs gravity: expected a [gravity] table with g != 0 "
                "(or pressure = 'zero')",
            )
        if b.velocity_field == "taylor_green" and scene.dimension != 2:
            raise ctx.problem(
                f"{key}.velocity_field",
                f"'taylor_green' is defined for dimension 2 only, not {scene.dimension}",
            )
        if b.pressure == "taylor_green":
            if b.velocity_field != "taylor_green":
                raise ctx.problem(
                    f"{key}.pressure",
                    "'taylor_green' pressure belongs to the Taylor-Green velocity field: "
                    "expected velocity_field = 'taylor_green'",
                )
            # The inverse Tait equation needs 1 + gamma p_min / (rho0 c_s^2) > 0 with the
            # Taylor-Green minimum p_min = -rho0 U^2 / 2.
            fl = scene.fluid
            if 1.0 - fl.gamma * b.amplitude**2 / (2.0 * fl.c_s**2) <= 0.0:
                raise ctx.problem(
                    "fluid.c_s",
                    f"c_s = {fl.c_s!r} is too small for the Taylor-Green pressure of "
                    f"{key} (amplitude {b.amplitude!r}): expected c_s > "
                    f"{math.sqrt(fl.gamma / 2.0) * abs(b.amplitude):.4g}",
                )


def _check_walls(scene: Scene, ctx: _Context) -> None:
    """Walls not narrower than a spacing, with no face on a periodic axis, their layers
    inside the domain, and no block reaching into their layers."""
    dx, dom = scene.spacing, scene.domain
    tol = _TOL * dx
    for i, w in enumerate(scene.walls):
        key = f"wall.{i}"
        _check_box(key, w, ctx)
        lo, hi = _wall_extent(w, dx)
        for d, ax in enumerate(_AXES[: scene.dimension]):
            if lattice_count(w.upper[d] - w.lower[d], dx) < 1:
                raise ctx.problem(
                    key,
                    f"inner extent {w.upper[d] - w.lower[d]!r} along {ax} is narrower than "
                    f"the spacing {dx!r}: expected an extent >= spacing",
                )
            for face, outer, outside in (
                (f"-{ax}", lo[d], lo[d] < dom.lower[d] - tol),
                (f"+{ax}", hi[d], hi[d] > dom.upper[d] + tol),
            ):
                if face not in w.faces:
                    continue
                if dom.periodic[d]:
                    raise ctx.problem(
                        f"{key}.faces",
                        f"face '{face}' lies on an axis that domain.periodic makes periodic: "
                        f"expected no wall face along {ax}",
                    )
                if outside:
                    raise ctx.problem(
                        key,
                        f"its {w.layers} layers behind face '{face}' reach {ax} = {outer:.6g} "
                        f"at spacing {dx!r}, outside the domain [{dom.lower[d]!r}, "
                        f"{dom.upper[d]!r}]: expected the wall layers inside the domain "
                        "(enlarge domain.lower/upper or use fewer layers)",
                    )
        for j, b in enumerate(scene.blocks):
            # The fluid must stay on the inner side of every listed face; a block that
            # reaches into the layers would put fluid particles inside the wall.
            for face in w.faces:
                d = _AXES.index(face[1])
                slab_lo, slab_hi = list(lo), list(hi)
                if face[0] == "-":
                    slab_hi[d] = w.lower[d]
                else:
                    slab_lo[d] = w.upper[d]
                if _overlap(b.lower, b.upper, slab_lo, slab_hi, tol):
                    raise ctx.problem(
                        f"block.{j}",
                        f"reaches into the layers of {key} behind face '{face}': expected "
                        f"the fluid on the inner side of the wall ({key}.lower/upper)",
                    )


def _check_periodic(scene: Scene, ctx: _Context) -> None:
    """Periodic axes long enough for the cell list, and closed by the blocks' lattices."""
    dx, dom = scene.spacing, scene.domain
    tol = _TOL * dx
    for d, ax in enumerate(_AXES[: scene.dimension]):
        if not dom.periodic[d]:
            continue
        length = dom.upper[d] - dom.lower[d]
        # The cell list needs at least three cells of the neighbour-list radius (the
        # support 2h plus the Verlet skin) along a periodic axis, or a particle would meet
        # the same neighbour twice (through both images).
        need = 3 * (SUPPORT + VERLET_SKIN) * scene.smoothing_length
        if length < need:
            raise ctx.problem(
                "domain.periodic",
                f"periodic axis {ax} has length {length:.6g} < 3 x (kernel support 2h + "
                f"skin {VERLET_SKIN:g}h) = {need:.6g}: expected a longer domain or a smaller "
                f"spacing",
            )
        # A block that fills the periodic axis must meet itself across the seam one spacing
        # apart, as everywhere else: the spacing must divide the length.
        n = length / dx
        for i, b in enumerate(scene.blocks):
            spans = abs(b.lower[d] - dom.lower[d]) <= tol and abs(b.upper[d] - dom.upper[d]) <= tol
            if spans and abs(n - round(n)) > _TOL * max(1.0, n):
                raise ctx.problem(
                    "spacing",
                    f"{dx!r} does not divide the periodic length {length:.6g} along {ax} "
                    f"that block.{i} fills ({n:.6g} spacings): expected spacing = "
                    f"{length:.6g}/n so that the lattice closes across the periodic seam",
                )


def _overlap(lo1, hi1, lo2, hi2, tol) -> bool:
    """Whether two boxes share a volume (touching faces do not count)."""
    return all(min(h1, h2) - max(l1, l2) > tol for l1, h1, l2, h2 in zip(lo1, hi1, lo2, hi2))


def _wall_extent(wall: Wall, spacing: float) -> tuple[list[float], list[float]]:
    """The box covered by a wall's particles: the inner box grown by ``layers * spacing``
    across each listed face."""
    thick = wall.layers * spacing
    lo, hi = list(wall.lower), list(wall.upper)
    for d, ax in enumerate(_AXES[: len(lo)]):
        if f"-{ax}" in wall.faces:
            lo[d] -= thick
        if f"+{ax}" in wall.faces:
            hi[d] += thick
    return lo, hi


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a command-line override ``"key=value"`` into ``(key, value)``.

    The value is read as a TOML value, so ``[0, -9.81]``, ``true``, ``1e-3``, ``80`` and
    ``"text"`` have their TOML types; anything that is not valid TOML (``hydrostatic``) is
    kept as a plain string.

    Examples
    --------
    >>> parse_override("gravity.g=[0, -9.81]")
    ('gravity.g', [0, -9.81])
    >>> parse_override("block.0.pressure=hydrostatic")
    ('block.0.pressure', 'hydrostatic')
    """
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise SceneError(f"override {text!r}: expected KEY=VALUE, e.g. 'spacing=0.02'")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _plain(value: Any) -> Any:
    """Python values of an override as TOML would give them (tuples and numpy to lists)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _flatten(overrides: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """Dotted keys from possibly nested mappings: {"fluid": {"c_s": 20}} -> fluid.c_s."""
    flat = []
    for key, value in overrides.items():
        key = re.sub(r"\[(\d+)\]", r".\1", str(key))
        if isinstance(value, Mapping) and value and key in _TABLES:
            flat += [(f"{key}.{k}", v) for k, v in _flatten(value)]
        else:
            flat.append((key, value))
    return flat


def _apply_overrides(data: dict, overrides: list[tuple[str, Any]], ctx: _Context) -> dict:
    """Apply dotted-key overrides in place; return dotted key -> override text."""
    origins = {}
    for key, value in overrides:
        value = _plain(value)
        text = f"{key}={_show(value)}"
        parts = key.split(".")
        head = parts[0]

        def fail(message, key=key, text=text):
            return SceneError(f"override '{text}' for {ctx.where}: '{key}' {message}")

        if head in _TOP:
            if len(parts) > 1:
                raise ctx.unknown(key, list(_TOP), "", override=text)
            data[head] = value
        elif head in _TABLES:
            fields = _TABLES[head]
            if len(parts) != 2:
                raise fail(f"is a table; set one of its keys, e.g. '{head}.{next(iter(fields))}'")
            if parts[1] not in fields:
                raise ctx.unknown(key, list(fields), f"{head}.", override=text)
            table = data.setdefault(head, {})
            if not isinstance(table, dict):
                raise fail(f"cannot be set: '{head}' is not a table in the file")
            table[parts[1]] = value
        elif head in _ARRAYS:
            fields, items = _ARRAYS[head], data.get(head, [])
            if len(parts) == 1:
                data[head] = value  # a whole array of tables, checked like the file
            elif not parts[1].isdigit():
                example = f"{head}.0.{parts[1]}" if parts[1] in fields else f"{head}.0.lower"
                raise fail(f"needs an index: expected '{head}.<index>.<key>', e.g. '{example}'")
            elif not isinstance(items, list) or int(parts[1]) >= len(items):
                count = len(items) if isinstance(items, list) else 0
                raise fail(f"has index {parts[1]}, but the scene has {count} [[{head}]] tables")
            elif len(parts) == 2:
                items[int(parts[1])] = value
            elif len(parts) == 3 and parts[2] in fields:
                items[int(parts[1])][parts[2]] = value
            else:
                prefix = f"{head}.{parts[1]}."
                raise ctx.unknown(key, list(fields), prefix, override=text)
        else:
            raise ctx.unknown(key, list(_TOP) + list(_TABLES) + list(_ARRAYS), "", override=text)
        origins[key] = text
    return origins


# --------------------------------------------------------------------------- TOML writing


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key, ensure_ascii=False)


def _toml_value(value: Any) -> str:
    """One value as TOML text (raises TypeError for what TOML cannot hold)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # '0.02', '1e-05', '1e+20': all valid TOML floats
    if isinstance(value, str):
        # JSON escapes are TOML escapes; TOML also forbids a raw DEL.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007F")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        inner = ", ".join(f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) as TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _dump_toml(data: Mapping) -> str:
    """Write a nested dict as TOML: scalars first, then [tables], then [[arrays]]."""
    lines: list[str] = []

    def table(tab: Mapping, path: list[str]) -> None:
        for k, v in tab.items():
            if not isinstance(v, Mapping) and not _is_table_array(v):
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in tab.items():
            name = ".".join(_toml_key(p) for p in path + [k])
            if isinstance(v, Mapping):
                lines.extend(["", f"[{name}]"])
                table(v, path + [k])
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    table(item, path + [k])

    table(data, [])
    return "\n".join(lines).lstrip("\n") + "\n"


# --------------------------------------------------------------------------- loading


def _scenes_dir():
    return resources.files("solver").joinpath("scenes")


def list_scenes() -> list[tuple[str, str]]:
    """The bundled scenes as ``(name, description)``, sorted by name."""
    out = []
    for entry in _scenes_dir().iterdir():
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out.append((entry.name[: -len(".toml")], str(data.get("description", ""))))
    return sorted(out)


def _read_source(name_or_path: str | Path) -> tuple[str, str, str, str]:
    """(text, scene name, source, where) of a bundled scene name or a path to a file."""
    text_form = str(name_or_path)
    is_path = (
        isinstance(name_or_path, Path)
        or text_form.endswith(".toml")
        or "/" in text_form
        or "\\" in text_form
        or Path(text_form).exists()
    )
    if is_path:
        path = Path(text_form)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise SceneError(f"cannot read scene file {text_form}: {err.strerror}") from err
        return text, path.stem, str(path), str(path)
    entry = _scenes_dir().joinpath(f"{text_form}.toml")
    if not entry.is_file():
        names = [n for n, _ in list_scenes()]
        close = difflib.get_close_matches(text_form, names, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise SceneError(
            f"unknown scene {text_form!r}: {hint}expected a bundled scene "
            f"({', '.join(names)}) or a path to a .toml file"
        )
    return entry.read_text(encoding="utf-8"), text_form, f"bundled:{text_form}", entry.name


def scene_from_toml(
    text: str,
    *,
    name: str = "scene",
    source: str = "<string>",
    where: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Scene:
    """Build a validated scene from TOML text (e.g. the ``scene_toml`` kept in a history).

    Parameters
    ----------
    text : str
        The scene in the TOML layout of this module.
    name, source : str
        Stored on the scene; ``where`` (default: ``source``) names it in error messages.
    overrides : mapping, optional
        Dotted keys -> values, as for :func:`load_scene`.
    """
    where = where or source
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{where}: not valid TOML: {err}") from err
    pairs = _flatten(overrides or {})
    origins = _apply_overrides(data, pairs, _Context(where))
    if pairs:
        applied = " ".join(origins.values())
        text = f"# {source} with overrides: {applied}\n" + _dump_toml(data)
    return _build_scene(
        data, name=name, source=source, toml_text=text, ctx=_Context(where, origins)
    )


def load_scene(
    name_or_path: str | Path, overrides: Mapping[str, Any] | None = None, **kw_overrides: Any
) -> Scene:
    """Load, override and validate a scene.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled scene name (see :func:`list_scenes`), or a path to a ``.toml`` file
        (anything ending in ``.toml``, containing a path separator, or an existing file).
    overrides : mapping, optional
        Dotted keys -> values, applied in order on top of the file: ``{"spacing": 0.02,
        "fluid.c_s": 20, "numerics.alpha": 0.1, "gravity.g": [0, -9.81],
        "block.0.upper": [1, 2]}``. Values have TOML types (use :func:`parse_override` for
        ``"key=value"`` strings from a command line).
    **kw_overrides
        The same as keywords, with ``__`` for ``.``: ``spacing=0.05, fluid__c_s=20``.
        Applied after ``overrides``.

    Returns
    -------
    Scene
        Frozen and validated; ``toml_text`` is the file's text, or, with overrides, the
        effective TOML after them, and ``source`` is the path or ``"bundled:<name>"``.

    Raises
    ------
    SceneError
        For an unknown scene, invalid TOML, an unknown key (with a suggestion), a missing,
        mistyped or impossible value, naming the file, the dotted key, the value and what
        was expected.
    """
    text, name, source, where = _read_source(name_or_path)
    merged = dict(overrides or {})
    merged.update({k.replace("__", "."): v for k, v in kw_overrides.items()})
    return scene_from_toml(text, name=name, source=source, where=where, overrides=merged)
