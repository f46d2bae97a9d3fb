"""The documentation's scene key reference against the key table it is generated from.

docs/_ext/scene_reference.py writes docs/reference/scene_keys.md from solver/scene/keys.py
when the documentation builds. Here its Markdown is parsed back and compared, key by key,
with the table the scene reader uses and with the dataclass defaults read independently,
so a generator that drops, mislabels or invents a key fails (as data_schema.md is tested
against the schema: tests/solver_tests/test_schema_doc.py).
"""

import dataclasses
import importlib.util
import inspect
import re
import subprocess
from pathlib import Path

import pytest

from solver.core.kernels import DEFAULT_NEIGHBOURS
from solver.scene import checks, keys
from solver.scene.model import Scene

ROOT = Path(__file__).resolve().parents[1]
GENERATOR = ROOT / "docs" / "_ext" / "scene_reference.py"


def _load_generator():
    spec = importlib.util.spec_from_file_location("scene_reference", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def page():
    return _load_generator().scene_reference_markdown()


def tables(text):
    """{heading: {key: row}} of the page's Markdown tables, by the ``##`` heading above."""
    found, heading, header = {}, None, None
    for line in text.splitlines():
        if line.startswith("## "):
            heading, header = line[3:].strip().strip("`"), None
            continue
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if header is None:
            header = cells
            found[heading] = {}
        elif not all(re.fullmatch(r":?-+:?", c) for c in cells):
            row = dict(zip(header, (c.replace("\\|", "|") for c in cells)))
            found[heading][row["key"].strip("`")] = row
    return found


def sections():
    """(heading, key table, dataclass) of every part of a scene, as the reader knows them."""
    yield "Top-level keys", keys.TOP, Scene
    for name, s in keys.SECTIONS.items():
        yield (f"[[{name}]]" if s.many else f"[{name}]"), s.keys, s.cls


def test_every_key_and_no_other(page):
    found = tables(page)
    expected = {heading: list(table) for heading, table, _ in sections()}
    assert {h: list(rows) for h, rows in found.items()} == expected


def test_required_type_and_accepts_match_the_key_table(page):
    found = tables(page)
    for heading, table, _ in sections():
        for name, k in table.items():
            row = found[heading][name]
            assert row["required"] == ("yes" if k.required else "no"), (heading, name)
            assert row["accepts"] == k.expected, (heading, name)
            for choice in k.choices:
                assert choice in row["type"], (heading, name, choice)


def _field_default(cls, toml_name):
    for f in dataclasses.fields(cls):
        rule = f.metadata.get("scene_key")
        if rule is not None and (rule.toml_name or f.name) == toml_name:
            return f.default
    raise AssertionError(f"{cls.__name__} has no key {toml_name}")


def test_defaults_match_the_dataclasses(page):
    """Scalar defaults as TOML writes them; a required key shows none ('-')."""
    found = tables(page)
    for heading, table, cls in sections():
        for name, k in table.items():
            shown = found[heading][name]["default"]
            value = _field_default(cls, name)
            if k.required:
                assert shown == "-", (heading, name)
            elif isinstance(value, bool):
                assert shown == str(value).lower(), (heading, name)
            elif isinstance(value, str):
                assert shown == f'"{value}"', (heading, name)
            elif isinstance(value, (int, float)):
                assert float(shown) == value, (heading, name)
            elif value is None and name != "neighbours":
                assert shown == "none", (heading, name)
    neighbours = found["Top-level keys"]["neighbours"]["default"]
    for dim, n in DEFAULT_NEIGHBOURS.items():
        assert f"{dim}D: {n:g}" in neighbours


def test_units_come_from_the_phrases(page):
    found = tables(page)
    assert found["Top-level keys"]["spacing"]["unit"] == "m"
    assert found["[fluid]"]["c_s"]["unit"] == "m/s"
    assert found["Top-level keys"]["neighbours"]["unit"] == "-"   # "[4, 1000]" is a range
    assert found["[numerics]"]["dt"]["unit"] == "s"


def test_every_key_has_its_meaning_from_the_table(page):
    """The meaning column is the key table's: the rule's own, else the phrase's closing
    parenthesis without its unit; no key is left without one."""
    found = tables(page)
    for heading, table, _ in sections():
        for name, k in table.items():
            assert k.meaning, f"{heading} {name}: no meaning (give key(..., meaning=...))"
            assert found[heading][name]["meaning"] == k.meaning, (heading, name)
    assert found["[fluid]"]["c_s"]["meaning"] == "speed of sound"   # "[m/s]" dropped
    assert found["[numerics]"]["scheme"]["meaning"] == "the discretisation (above)"
    assert found["Top-level keys"]["neighbours"]["meaning"] == "target neighbour count"


def test_the_scene_docstring_points_to_the_reference_instead_of_a_copy():
    """solver.scene's docstring names the generated page and lists no key of its own."""
    import solver.scene

    doc = solver.scene.__doc__
    assert "docs/reference/scene_keys.md" in doc
    assert not re.search(r"^\s*\w+ = ", doc, re.MULTILINE), "a TOML key = value line"
    assert "[numerics]" not in doc and "[[block]]" not in doc


def test_every_cross_key_check_is_listed(page):
    called = set(re.findall(r"(_check_\w+)\(", inspect.getsource(checks.check_scene)))
    called |= {"check_inlet_values", "check_tracer_values"}
    listed = set(re.findall(r"\(`(\w+)`\)$", page, re.MULTILINE))
    assert called == listed
    for name in called:
        assert getattr(checks, name).__doc__, f"solver/scene/checks.py: {name} has no docstring"


def test_the_generated_page_is_not_committed():
    """It is written at build time; a committed copy could go stale unseen."""
    out = subprocess.run(["git", "check-ignore", "-q", "docs/reference/scene_keys.md"],
                         cwd=ROOT, capture_output=True, check=False)
    if out.returncode == 128:
        pytest.skip("not a git checkout")
    assert out.returncode == 0, "docs/reference/scene_keys.md must be git-ignored (generated)"
