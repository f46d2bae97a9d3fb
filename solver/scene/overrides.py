"""Overrides: ``--set KEY=VALUE`` and ``load_scene(..., overrides)`` on top of a file.

Keys are dotted (``spacing``, ``fluid.c_s``, ``gravity.g``, ``block.0.upper``; also
``block[0].upper``); the valid ones are those of the key table (:mod:`solver.scene.keys`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from .errors import Context, show
from .keys import ARRAYS, TABLES, TOP, top_level_names
from .model import SceneError
from .toml_format import tomllib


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
    except RecursionError:
        raise SceneError(f"override '{key}=...': value nested too deeply: expected a TOML "
                         "value such as 0.02 or [0, -9.81]") from None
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


def flatten(overrides: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """Dotted keys from possibly nested mappings: {"fluid": {"c_s": 20}} -> fluid.c_s."""
    flat = []
    for key, value in overrides.items():
        key = re.sub(r"\[(\d+)\]", r".\1", str(key))
        if isinstance(value, Mapping) and value and key in TABLES:
            flat += [(f"{key}.{k}", v) for k, v in flatten(value)]
        else:
            flat.append((key, value))
    return flat


def _set_in_table(data: dict, parts: list[str], value, text: str, ctx: Context, fail) -> None:
    """``table.key = value``, creating the table when the file has none."""
    head, fields = parts[0], TABLES[parts[0]].keys
    if len(parts) != 2:
        raise fail(f"is a table; set one of its keys, e.g. '{head}.{next(iter(fields))}'")
    if parts[1] not in fields:
        raise ctx.unknown(".".join(parts), list(fields), f"{head}.", override=text)
    table = data.setdefault(head, {})
    if not isinstance(table, dict):
        raise fail(f"cannot be set: '{head}' is not a table in the file")
    table[parts[1]] = value


def _set_in_array(data: dict, parts: list[str], value, text: str, ctx: Context, fail) -> None:
    """``array = [...]``, ``array.i = {...}`` or ``array.i.key = value`` for an existing i."""
    head = parts[0]
    fields, items = ARRAYS[head].keys, data.get(head, [])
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
        raise ctx.unknown(".".join(parts), list(fields), prefix, override=text)


def apply_overrides(data: dict, overrides: list[tuple[str, Any]], ctx: Context) -> dict:
    """Apply dotted-key overrides in place; return dotted key -> override text."""
    origins = {}
    for key, value in overrides:
        value = _plain(value)
        text = f"{key}={show(value)}"
        parts = key.split(".")
        head = parts[0]

        def fail(message, key=key, text=text):
            return SceneError(f"override '{text}' for {ctx.where}: '{key}' {message}")

        if head in TOP:
            if len(parts) > 1:
                raise ctx.unknown(key, list(TOP), "", override=text)
            data[head] = value
        elif head in TABLES:
            _set_in_table(data, parts, value, text, ctx, fail)
        elif head in ARRAYS:
            _set_in_array(data, parts, value, text, ctx, fail)
        else:
            raise ctx.unknown(key, top_level_names(), "", override=text)
        origins[key] = text
    return origins
