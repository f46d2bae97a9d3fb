"""Scene error messages: the file, the dotted key, the override that set it, the bad value
and what was expected; with a suggestion for a misspelled key."""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .keys import all_keys
from .model import SceneError
from .toml_format import toml_value


@dataclass(frozen=True)
class Context:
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
            f"{self.where}: invalid value {show(value)} for '{key}'{self._origin(key)}: "
            f"expected {expected}"
        )

    def problem(self, key: str, message: str) -> SceneError:
        return SceneError(f"{self.where}: '{key}'{self._origin(key)}: {message}")

    def missing(self, key: str, expected: str) -> SceneError:
        return SceneError(f"{self.where}: missing required key '{key}': expected {expected}")

    def unknown(self, key: str, valid: list[str], prefix: str, override: str | None = None):
        where = f"override '{override}' for {self.where}" if override else self.where
        hint = suggest(key, valid, prefix)
        return SceneError(f"unknown key '{key}' in {where}; {hint}")


def show(value: Any) -> str:
    """A value as the user would write it in TOML (falls back to repr)."""
    try:
        return toml_value(value)
    except TypeError:
        return repr(value)


def suggest(key: str, valid: list[str], prefix: str) -> str:
    """'did you mean ...?' for a misspelled key, looking first in its own table."""
    leaf = key.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(leaf, valid, n=1, cutoff=0.6)
    if close:
        return f"did you mean '{prefix}{close[0]}'?"
    # The right name in the wrong table, e.g. a top-level 'c_s' for 'fluid.c_s'.
    leaves = {k.rsplit(".", 1)[-1]: k for k in all_keys()}
    close = difflib.get_close_matches(leaf, list(leaves), n=1, cutoff=0.8)
    if close:
        return f"did you mean '{leaves[close[0]]}'?"
    listed = ", ".join(f"'{prefix}{k}'" for k in valid)
    return f"valid keys here: {listed}"
