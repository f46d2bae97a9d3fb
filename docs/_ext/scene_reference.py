"""The scene key reference, generated from the key table so that it cannot drift.

Every key of a scene file is a field of a dataclass of :mod:`solver.scene.model`;
:mod:`solver.scene.keys` derives the table the reader uses (:data:`~solver.scene.keys.TOP`,
:data:`~solver.scene.keys.SECTIONS`). This module writes that same table as Markdown:
every key with its type, whether it is required, its default, its unit, its meaning and
what it accepts (the phrase of the error messages, which states the range check), each
taken from the key table (:func:`solver.scene.keys.unit_of`,
:attr:`solver.scene.keys.Key.meaning`) and nothing written here, then the checks
that involve several keys (:mod:`solver.scene.checks`, from their docstrings).

As a Sphinx extension it writes ``docs/reference/scene_keys.md`` before the sources are
read (git-ignored: always regenerated); ``tests/test_scene_reference.py`` compares the
output with the key table. Run it alone to print the page::

    .venv/bin/python docs/_ext/scene_reference.py
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path

OUTPUT = Path(__file__).resolve().parents[1] / "reference" / "scene_keys.md"

#: The kind of a key (solver.scene.keys.Key.kind) in the reference's words.
KIND_WORDS = {
    "number": "number",
    "int": "integer",
    "bool": "bool",
    "str": "string",
    "choice": "string (choice)",
    "vector": "list of numbers, one per dimension",
    "bools": "list of bools, one per dimension",
    "faces": "list of face names",
}

HEADER = ("| key | type | required | default | unit | meaning | accepts |\n"
          "|---|---|---|---|---|---|---|")


def unit_of(expected: str) -> str:
    """The unit a key's phrase states (:func:`solver.scene.keys.unit_of`), or '-'."""
    from solver.scene.keys import unit_of as from_the_table

    return from_the_table(expected)


def _fields(cls) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _filled_in(cls, name: str) -> str:
    """What ``__post_init__`` puts in an empty default, in 2D and 3D (e.g. zero velocity)."""
    shown = []
    for dim in (2, 3):
        args = {}
        for f in dataclasses.fields(cls):
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                args[f.name] = (0.0,) * dim if "tuple" in str(f.type) else 1.0
        try:
            value = getattr(cls(**args), name)
        except (TypeError, ValueError):  # needs more than placeholders: say so plainly
            return "set from the dimension"
        shown.append(f"{dim}D: {_literal(value)}")
    return "; ".join(shown)


def _literal(value) -> str:
    """A default as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    return repr(value)


def default_of(cls, name: str) -> str:
    """A field's default as the reference shows it ('-' when the key has none)."""
    from solver.core.kernels import DEFAULT_NEIGHBOURS

    f = _fields(cls)[name]
    if cls.__name__ == "Scene" and name == "neighbours":
        return "; ".join(f"{d}D: {n:g}" for d, n in sorted(DEFAULT_NEIGHBOURS.items()))
    if f.default is not dataclasses.MISSING:
        if f.default is None:
            return "none"
        if f.default == ():
            return _filled_in(cls, name)
        return _literal(f.default)
    return "-"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def key_rows(cls, keys: dict) -> list[str]:
    """One table row per value key of a dataclass (``keys``: name -> solver.scene.keys.Key)."""
    by_toml = {}
    for f in dataclasses.fields(cls):
        rule = f.metadata.get("scene_key")
        if rule is not None:
            by_toml[rule.toml_name or f.name] = f.name
    rows = []
    for name, k in keys.items():
        kind = KIND_WORDS[k.kind]
        if k.choices:
            kind += ": " + ", ".join(f'`"{c}"`' if k.kind == "choice" else f"`{c}`"
                                     for c in k.choices)
        required = "yes" if k.required else "no"
        rows.append(f"| `{name}` | {_cell(kind)} | {required} | "
                    f"{_cell(default_of(cls, by_toml[name]))} | {_cell(unit_of(k.expected))} | "
                    f"{_cell(k.meaning)} | {_cell(k.expected)} |")
    return rows


def _doc(cls) -> str:
    """A dataclass's docstring, as prose (roles kept: MyST's {role} form)."""
    text = inspect.cleandoc(cls.__doc__ or "")
    text = re.sub(r":(\w+):`~?([^`]+)`", r"{\1}`\2`", text)
    return text.replace("``", "`")


def section_text(name: str, section) -> list[str]:
    """The heading, description and key table of one ``[table]`` or ``[[array]]``."""
    title = f"[[{name}]]" if section.many else f"[{name}]"
    lines = [f"## `{title}`", ""]
    status = "required" if section.required else "optional"
    what = "an array of tables (repeat it)" if section.many else "a table"
    lines += [f"{what.capitalize()}, {status}"
              + (f": {section.expected}" if section.expected else "") + ".", ""]
    lines += [_doc(section.cls), ""]
    if section.unwrap:
        lines += [(f"The scene stores its `{section.unwrap}` itself; overrides and messages "
                   f"name it `{name}.{section.unwrap}`."), ""]
    lines += [HEADER, *key_rows(section.cls, section.keys), ""]
    return lines


def cross_checks() -> list[str]:
    """The checks that involve several keys, one line each, from their docstrings."""
    from solver.scene import checks

    names = re.findall(r"^\s+(_check_\w+)\(", inspect.getsource(checks.check_scene), re.MULTILINE)
    funcs = [checks.check_inlet_values, checks.check_tracer_values]
    funcs += [getattr(checks, n) for n in dict.fromkeys(names)]
    lines = []
    for func in funcs:
        doc = " ".join(inspect.cleandoc(func.__doc__ or func.__name__).split())
        lines.append(f"- {doc.replace('``', '`')} (`{func.__name__}`)")
    return lines


def scene_reference_markdown() -> str:
    """The whole reference page as Markdown."""
    from solver.scene import keys
    from solver.scene.model import Scene

    lines = [
        ("<!-- Generated by docs/_ext/scene_reference.py from solver/scene/keys.py: "
         "do not edit. -->"),
        "# Scene key reference",
        "",
        ("Every key a scene file accepts, generated from the key table "
         "(`solver/scene/keys.py`, derived from the dataclasses of `solver/scene/model.py`) "
         "when the documentation is built, so it lists exactly what the reader accepts. "
         "*accepts* is the phrase an error message prints for a wrong type or a value out "
         "of range: it states the range check; *meaning* says what the key is. A run records "
         "every key in its history (data_schema.md, *Global attributes*, the *Scene key* "
         "column). The same dotted keys work as overrides: "
         "`--set numerics.alpha=0.1`, `--set block.0.velocity=[1, 0]` "
         "({doc}`../guide/writing_scenes`)."),
        "",
        "## Top-level keys",
        "",
        HEADER,
        *key_rows(Scene, keys.TOP),
        "",
    ]
    for name, section in keys.SECTIONS.items():
        lines += section_text(name, section)
    lines += ["## Checks across keys", "",
              ("After each key is read and range-checked alone, the scene is checked as a "
               "whole (`solver/scene/checks.py`); each check's error names the dotted key:"),
              "", *cross_checks(), ""]
    return "\n".join(lines)


def write_reference(app=None) -> None:
    """Write the page, touching the file only when its text changed (no needless rebuild)."""
    text = scene_reference_markdown()
    if not OUTPUT.exists() or OUTPUT.read_text() != text:
        OUTPUT.parent.mkdir(parents=True, exist_ok=True)
        OUTPUT.write_text(text)


def setup(app):
    """Sphinx entry point: regenerate the page when a build starts."""
    app.connect("builder-inited", write_reference)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    print(scene_reference_markdown())
