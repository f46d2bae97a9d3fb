"""Reading values: every key checked for its type and range as the key table states it
(:mod:`solver.scene.keys`), and unknown keys refused with a suggestion."""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Mapping
from typing import Any

from .errors import Context
from .keys import ARRAYS, TABLES, TOP, Key, top_level_names
from .model import faces_of


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _convert_list(key: str, value: Any, fld: Key, dimension: int, ctx: Context) -> tuple:
    """A "vector", "bools" or "faces" value, as a tuple."""
    if fld.kind == "faces":
        valid = faces_of(dimension)
        want = f"{fld.expected} out of {', '.join(repr(f) for f in valid)}"
        if (
            not isinstance(value, (list, tuple))
            or not value
            or not all(isinstance(f, str) and f in valid for f in value)
            or len(set(value)) != len(value)
        ):
            raise ctx.invalid(key, value, want)
        return tuple(value)
    want = f"{fld.expected}, i.e. {dimension} values for dimension {dimension}"
    if not isinstance(value, (list, tuple)) or len(value) != dimension:
        raise ctx.invalid(key, value, want)
    if fld.kind == "vector":
        if not all(_is_number(v) and math.isfinite(v) for v in value):
            raise ctx.invalid(key, value, want)
        return tuple(float(v) for v in value)
    if not all(isinstance(v, bool) for v in value):
        raise ctx.invalid(key, value, want)
    return tuple(value)


def convert(key: str, value: Any, fld: Key, dimension: int, ctx: Context) -> Any:
    """Check the type and range of one value and return it as the scene object stores it."""
    bad = ctx.invalid(key, value, fld.expected)
    kind = fld.kind
    if kind == "number":
        if not _is_number(value) or math.isnan(value) or (
                math.isinf(value) and not fld.infinite):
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
    elif kind in ("vector", "bools", "faces"):
        out = _convert_list(key, value, fld, dimension, ctx)
    else:  # pragma: no cover - a key table typo
        raise AssertionError(kind)
    if fld.check is not None and not fld.check(out):
        raise bad
    return out


def read_table(
    table: Mapping, fields: Mapping[str, Key], prefix: str, dimension: int, ctx: Context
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
        out[name] = convert(key, table[name], fld, dimension, ctx)
    return out


def check_keys(data: Mapping, ctx: Context) -> None:
    """Refuse unknown keys and mistyped tables anywhere, before any value is read, so that a
    misspelling is reported as such and not as the 'missing' key it was meant to be."""
    for key, value in data.items():
        if key in TOP:
            continue
        if key in TABLES:
            if not isinstance(value, Mapping):
                raise ctx.invalid(key, value, f"a table [{key}]{TABLES[key].hint}")
            fields = TABLES[key].keys
            for sub in value:
                if sub not in fields:
                    raise ctx.unknown(f"{key}.{sub}", list(fields), f"{key}.")
        elif key in ARRAYS:
            if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
                raise ctx.invalid(key, value, f"an array of tables, written [[{key}]]")
            fields = ARRAYS[key].keys
            for i, item in enumerate(value):
                for sub in item:
                    if sub not in fields:
                        prefix = f"{key}.{i}."
                        raise ctx.unknown(prefix + sub, list(fields), prefix)
        else:
            raise ctx.unknown(key, top_level_names(), "")
