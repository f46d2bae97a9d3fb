"""Scenes: small declarative TOML files read into typed, validated objects.

A scene says *what* to simulate: the fluid, the numerical parameters, gravity, the domain,
the blocks of fluid and the walls. :func:`load_scene` reads one (a bundled scene by name, or
any ``.toml`` file), applies command-line style overrides and checks everything before a
single particle is made, so that a mistake is reported with the file, the dotted key, the
bad value and what was expected, instead of surfacing as a NaN a thousand steps later.

Every key a scene file accepts, with its type, whether it is required, its default, its
unit and its meaning, is in the *Scene key reference* of the documentation
(``docs/reference/scene_keys.md``), generated from the key table (:mod:`~solver.scene.keys`)
when the documentation is built; ``python docs/_ext/scene_reference.py`` prints it. The
bundled scenes (``solver/scenes/*.toml``; ``python -m solver scenes`` lists them) are
worked examples. All quantities are SI.

Overrides are dotted keys, e.g. ``spacing``, ``fluid.c_s``, ``numerics.alpha``,
``gravity.g``, ``block.0.upper`` (``block[0].upper`` also works); see :func:`load_scene`
and :func:`parse_override`.

One concern per module: :mod:`~solver.scene.model` (the dataclasses; each key, its
expected value and its check stated once, on its field), :mod:`~solver.scene.keys` (the
key table derived from them), :mod:`~solver.scene.values` (each key's type and range),
:mod:`~solver.scene.checks` (checks across keys), :mod:`~solver.scene.build` (data ->
Scene), :mod:`~solver.scene.errors` (the messages), :mod:`~solver.scene.overrides`,
:mod:`~solver.scene.toml_format` (TOML text), :mod:`~solver.scene.toml_io` (files,
bundled scenes, :func:`load_scene`) and :mod:`~solver.scene.record` (a scene as data again,
for the record a history keeps).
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
