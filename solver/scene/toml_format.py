"""TOML text: the reader (tomllib, or tomli on Python 3.10) and a writer for scene data.

The writer turns an overridden scene back into the effective TOML a history keeps
(``scene_toml``), and shows values in error messages as the user would write them.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import sys
from collections.abc import Mapping
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["dump_toml", "toml_value", "tomllib"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key, ensure_ascii=False)


def toml_value(value: Any) -> str:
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
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        inner = ", ".join(f"{_toml_key(str(k))} = {toml_value(v)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) as TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def dump_toml(data: Mapping) -> str:
    """Write a nested dict as TOML: scalars first, then [tables], then [[arrays]]."""
    lines: list[str] = []

    def table(tab: Mapping, path: list[str]) -> None:
        for k, v in tab.items():
            if not isinstance(v, Mapping) and not _is_table_array(v):
                lines.append(f"{_toml_key(k)} = {toml_value(v)}")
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
