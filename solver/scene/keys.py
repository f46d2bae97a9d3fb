"""The table of scene keys, derived from the dataclasses of :mod:`solver.scene.model`.

Each field with a :class:`~solver.scene.model.KeyRule` is a key. Its kind follows from its
annotation: ``float`` a number, ``int`` an integer, ``bool``, ``str`` (a choice when the
rule lists choices), ``tuple[float, ...]`` a vector of one number per dimension,
``tuple[bool, ...]`` one bool per dimension, ``tuple[str, ...]`` a list of wall faces; a
dataclass is a ``[table]``, a tuple of dataclasses an array of tables ``[[name]]``.
A key is required when its field has no default (unless the rule says otherwise).
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .model import SCENE_KEY, Scene, has_default

#: Annotation -> kind of a value key.
_KINDS = {
    float: "number",
    int: "int",
    bool: "bool",
    str: "str",
    tuple[float, ...]: "vector",
    tuple[bool, ...]: "bools",
    tuple[str, ...]: "faces",
}


@dataclass(frozen=True)
class Key:
    """How one TOML key is read: its type, whether it is required, and its valid range.

    ``kind`` is one of "number", "int", "bool", "str", "choice", "vector" (one number per
    dimension), "bools" (one bool per dimension) or "faces". ``expected`` is the phrase used
    in error messages, for wrong types and out-of-range values alike; ``meaning`` says what
    the key is (:func:`meaning_of`).
    """

    kind: str
    expected: str
    required: bool = False
    check: Callable[[Any], bool] | None = None
    choices: tuple[str, ...] = ()
    infinite: bool = False  # a number that may be inf
    meaning: str = ""


@dataclass(frozen=True)
class Section:
    """A ``[table]`` (``many`` False) or an array of tables ``[[name]]`` of the scene.

    ``attribute`` is the :class:`~solver.scene.model.Scene` field that stores it, ``cls`` the
    dataclass built from its keys, ``unwrap`` the one key stored instead of the dataclass.
    ``expected`` says what a missing required array should be; ``hint`` follows "a table
    [name]" when the table is mistyped.
    """

    name: str
    attribute: str
    cls: type
    keys: dict[str, Key]
    many: bool
    required: bool
    expected: str = ""
    unwrap: str | None = None
    hint: str = ""


def _without_none(annotation):
    """``X | None`` -> X (an optional key is still of kind X)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _section_type(annotation) -> tuple[type | None, bool]:
    """(dataclass, many) of a table or array annotation; (None, False) for a value key."""
    annotation = _without_none(annotation)
    if dataclasses.is_dataclass(annotation):
        return annotation, False
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple and args and dataclasses.is_dataclass(args[0]):
        return args[0], True
    return None, False


def _keyed_fields(cls):
    """(field, rule, resolved annotation) of every field of ``cls`` that is a scene key."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        rule = f.metadata.get(SCENE_KEY)
        if rule is not None:
            yield f, rule, hints[f.name]


# A unit in a key's phrase, in square brackets: "[m/s]". It starts with a letter, so
# "[4, 1000]" is a range, not a unit.
_UNIT = re.compile(r"\s*\[([A-Za-z][^\]]*)\]")


def unit_of(expected: str) -> str:
    """The unit a key's phrase states (``"... (speed of sound [m/s])"`` -> ``"m/s"``), or
    '-' for none."""
    match = _UNIT.search(expected)
    return match.group(1) if match else "-"


def meaning_of(rule) -> str:
    """What a key is: its rule's ``meaning``, else the closing parenthesis of its phrase
    without the unit ("a number > 0 (speed of sound [m/s])" -> "speed of sound")."""
    if rule.meaning:
        return rule.meaning
    match = re.search(r"\(([^()]*)\)\s*$", rule.expected)
    return _UNIT.sub("", match.group(1)).strip() if match else ""


def _required(f, rule) -> bool:
    return not has_default(f) if rule.required is None else rule.required


def keys_of(cls) -> dict[str, Key]:
    """The value keys of a dataclass, in field order (its tables left out)."""
    keys = {}
    for f, rule, annotation in _keyed_fields(cls):
        if rule.table is not None or _section_type(annotation)[0] is not None:
            continue
        kind = "choice" if rule.choices and annotation is str else _KINDS[_without_none(annotation)]
        keys[rule.toml_name or f.name] = Key(kind, rule.expected, _required(f, rule), rule.check,
                                             rule.choices, rule.infinite, meaning_of(rule))
    return keys


def sections_of(cls) -> dict[str, Section]:
    """The tables and arrays of tables of a dataclass, in field order."""
    sections = {}
    for f, rule, annotation in _keyed_fields(cls):
        section, many = _section_type(annotation)
        section = rule.table or section
        if section is None:
            continue
        name = rule.toml_name or f.name
        sections[name] = Section(name, f.name, section, keys_of(section), many,
                                 _required(f, rule), rule.expected, rule.unwrap, rule.hint)
    return sections


#: The top-level value keys (``spacing``, ``end_time``, ...).
TOP = keys_of(Scene)
#: The tables and arrays of tables, in the scene's field order (the order they are read).
SECTIONS = sections_of(Scene)
#: The tables (``[fluid]``, ``[numerics]``, ...) and their keys.
TABLES = {name: s for name, s in SECTIONS.items() if not s.many}
#: The arrays of tables (``[[block]]``, ``[[wall]]``) and their keys.
ARRAYS = {name: s for name, s in SECTIONS.items() if s.many}


def top_level_names() -> list[str]:
    """Every valid top-level name: value keys, then tables, then arrays of tables."""
    return list(TOP) + list(TABLES) + list(ARRAYS)


def all_keys() -> list[str]:
    """Every valid dotted key, arrays of tables written with index 0 (for suggestions)."""
    keys = top_level_names()
    keys += [f"{t}.{k}" for t, section in TABLES.items() for k in section.keys]
    keys += [f"{t}.0.{k}" for t, section in ARRAYS.items() for k in section.keys]
    return keys
