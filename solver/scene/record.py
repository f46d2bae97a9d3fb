"""A scene as data again, for the record a history keeps of it (data_schema.md, *Global
attributes*): the value of one dotted key (:func:`value_of`) and every key with its value,
defaults filled in (:func:`scene_data`, :func:`full_toml`).

Both walk the key table (:mod:`solver.scene.keys`), so a key added to the model is
recorded with no change here; :func:`full_toml` is what :func:`~solver.scene.toml_io.
scene_from_toml` reads back to the same scene.
"""

from __future__ import annotations

from typing import Any

from .keys import SECTIONS, TOP
from .model import Scene
from .toml_format import dump_toml


def value_of(scene: Scene, dotted: str) -> Any:
    """The value of a top-level key or of a table's key (``spacing``, ``fluid.c_s``,
    ``gravity.g``) in ``scene``; None where the key has none or its table is absent.

    The keys of an array of tables (``block.lower``) have one value per entry: they are
    refused here (ValueError) and recorded by :func:`scene_data`.
    """
    table, _, name = dotted.rpartition(".")
    if not table:
        if name not in TOP:
            raise ValueError(f"{dotted!r} is not a top-level scene key")
        return getattr(scene, name)
    section = SECTIONS.get(table)
    if section is None or name not in section.keys or section.many:
        raise ValueError(f"{dotted!r} is not a key of a scene table")
    holder = getattr(scene, section.attribute)
    if holder is None or section.unwrap:  # an unwrapped table is stored as its one key
        return holder
    return getattr(holder, name)


def _plain(value: Any) -> Any:
    """A scene value as TOML data: tuples as lists."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _table_data(holder, keys) -> dict:
    """The keys of one table (or the top level) that have a value, as TOML data."""
    values = {name: getattr(holder, name) for name in keys}
    return {name: _plain(v) for name, v in values.items() if v is not None}


def scene_data(scene: Scene) -> dict:
    """Every key of ``scene`` with its value, defaults filled in, as the nested data a TOML
    file parses to; a key whose value is None (an optional key unset) and an absent
    table are left out, as they would be from the file."""
    data = _table_data(scene, TOP)
    for name, section in SECTIONS.items():
        value = getattr(scene, section.attribute)
        if value is None or (section.many and not value):
            continue
        if section.unwrap:
            data[name] = {section.unwrap: _plain(value)}
        elif section.many:
            data[name] = [_table_data(item, section.keys) for item in value]
        else:
            data[name] = _table_data(value, section.keys)
    return data


def full_toml(scene: Scene) -> str:
    """The scene as TOML with every key, defaults filled in (:func:`scene_data`)."""
    return dump_toml(scene_data(scene))
