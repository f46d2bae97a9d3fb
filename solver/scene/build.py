"""Parsed (and overridden) TOML -> a validated :class:`~solver.scene.model.Scene`: every
key read as the key table states it, then the checks across keys."""

from __future__ import annotations

import math
from collections.abc import Mapping

from solver.core.kernels import DEFAULT_NEIGHBOURS

from .checks import check_inlet_values, check_scene, check_tracer_values
from .errors import Context
from .keys import SECTIONS, TOP, Section
from .model import Scene
from .values import check_keys, convert, read_table


def _normalised_inlet(values: dict, ctx: Context) -> None:
    """The jet direction normalised (the key's check refused a zero vector)."""
    norm = math.sqrt(sum(c * c for c in values["direction"]))
    values["direction"] = tuple(c / norm for c in values["direction"])
    check_inlet_values(values, ctx)


#: Checks of a table's keys together, run as soon as the table is read.
_TABLE_CHECKS = {"inlet": _normalised_inlet, "tracers": check_tracer_values}


def _read_section(data: Mapping, section: Section, dim: int, ctx: Context):
    """The value a scene stores for one table or array of tables; None when it is absent
    and optional (the scene's default applies)."""
    name = section.name
    if section.many:
        items = data.get(name) or []
        if section.required and not items:
            raise ctx.missing(name, section.expected)
        return tuple(section.cls(**read_table(item, section.keys, f"{name}.{i}.", dim, ctx))
                     for i, item in enumerate(items))
    if name not in data:
        if section.required:
            # Reported as its first required key: the one the user has to write.
            first = next(k for k, fld in section.keys.items() if fld.required)
            raise ctx.missing(f"{name}.{first}", section.keys[first].expected)
        return None
    values = read_table(data[name], section.keys, f"{name}.", dim, ctx)
    if name in _TABLE_CHECKS:
        _TABLE_CHECKS[name](values, ctx)
    return values[section.unwrap] if section.unwrap else section.cls(**values)


def build_scene(data: Mapping, *, name: str, source: str, toml_text: str, ctx: Context) -> Scene:
    """Turn the parsed (and overridden) TOML into a validated :class:`Scene`."""
    check_keys(data, ctx)
    if "dimension" not in data:
        raise ctx.missing("dimension", TOP["dimension"].expected)
    # The dimension comes first: the length of every vector depends on it.
    dim = convert("dimension", data["dimension"], TOP["dimension"], 0, ctx)
    values = read_table(data, TOP, "", dim, ctx)
    values.setdefault("neighbours", float(DEFAULT_NEIGHBOURS[dim]))
    for section in SECTIONS.values():
        value = _read_section(data, section, dim, ctx)
        if value is not None:
            values[section.attribute] = value
    scene = Scene(name=name, source=source, toml_text=toml_text, **values)
    check_scene(scene, ctx)
    return scene

