"""data_schema.md, solver.core.schema and the files written must agree."""

import re
from pathlib import Path

import netCDF4
import numpy as np
import pytest
from test_history import write_example

from flowstruct import open_history
from solver.core import schema
from solver.scene import keys

DOC = Path(__file__).resolve().parents[2] / "data_schema.md"

ON_DISK = "On-disk variables"
PRESENTED = "Variables as `open_history` presents them"
ATTRIBUTES = "Global attributes"
KINDS = "Particle kinds"

# How the doc writes the schema's placeholders.
DOC_DTYPE = {"float (precision)": schema.PRECISION}
# How the doc writes an attribute that records no scene key, or all of them.
DOC_SCENE_KEY = {"-": "-", "every key": schema.EVERY_SCENE_KEY}
DOC_WHEN = {"always": schema.ALWAYS, "3D only": schema.ONLY_3D, "with parent": schema.ONLY_WITH_PARENT,
            "with energy": schema.ONLY_WITH_ENERGY}


def parse_tables(text):
    """Markdown tables by the ``##`` heading above them: {heading: [row dict, ...]}."""
    tables = {}
    heading = None
    header = None
    for line in text.splitlines():
        if line.startswith("## "):
            heading, header = line[3:].strip(), None
            continue
        if not line.startswith("|"):
            header = None
            continue
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            tables[heading] = []
        elif not all(re.fullmatch(r":?-+:?", cell) for cell in cells):
            tables[heading].append(dict(zip(header, cells)))
    return tables


def name_of(cell):
    match = re.fullmatch(r"`([^`]+)`", cell)
    assert match, f"data_schema.md: first column {cell!r} is not a name in backticks"
    return match.group(1)


def dims_of(cell):
    return tuple(dim.strip() for dim in cell.strip("()").split(","))


def units_of(cell, dimension):
    """'-' -> None; 'kg (3D), kg m-1 (2D)' -> the one for this dimension."""
    if cell == "-":
        return None
    if "(2D)" in cell or "(3D)" in cell:
        for part in cell.split(","):
            match = re.fullmatch(r"\s*(.+?)\s*\(([23])D\)\s*", part)
            if match and int(match.group(2)) == dimension:
                return match.group(1)
        raise AssertionError(f"data_schema.md: units {cell!r} have no {dimension}D entry")
    return cell


@pytest.fixture(scope="module")
def tables():
    return parse_tables(DOC.read_text())


def rows_by_name(tables, heading):
    assert heading in tables, f"data_schema.md has no table under '## {heading}'"
    return {name_of(row[next(iter(row))]): row for row in tables[heading]}


def _check_variable_rows(rows, specs):
    """Each documented variable has the schema's dims, dtype, presence and units."""
    assert set(rows) == set(specs), "documented vs schema variables"
    for name, spec in specs.items():
        row = rows[name]
        assert dims_of(row["Dims"]) == spec.dims, name
        assert DOC_DTYPE.get(row["dtype"], row["dtype"]) == spec.dtype, name
        assert DOC_WHEN[row["When"]] == spec.when, name
        for dimension in (2, 3):
            assert units_of(row["Units"], dimension) == spec.units_for(dimension), name


def test_on_disk_table_matches_schema(tables):
    _check_variable_rows(rows_by_name(tables, ON_DISK), schema.VARIABLES_BY_NAME)


def test_presented_table_matches_schema(tables):
    rows = rows_by_name(tables, PRESENTED)
    _check_variable_rows(rows, schema.PRESENTED_BY_NAME)
    for name, spec in schema.PRESENTED_BY_NAME.items():
        sources = tuple(s.strip() for s in rows[name]["Built from"].split(",") if s.strip())
        assert sources == spec.sources, name


def test_attribute_table_matches_schema(tables):
    rows = rows_by_name(tables, ATTRIBUTES)
    assert set(rows) == set(schema.ATTRIBUTES_BY_NAME), "documented vs schema attributes"
    for name, spec in schema.ATTRIBUTES_BY_NAME.items():
        row = rows[name]
        assert row["Type"] == spec.type, name
        assert (row["Units"] if row["Units"] != "-" else None) == spec.units, name
        assert row["Required"] == ("yes" if spec.required else "no"), name
        assert DOC_SCENE_KEY.get(row["Scene key"], row["Scene key"].strip("`")) == \
            (spec.scene_key or "-"), name
    documented_required = {name for name, row in rows.items() if row["Required"] == "yes"}
    assert documented_required == set(schema.REQUIRED_FILE_ATTRIBUTES)
    assert set(schema.REQUIRED_ATTRIBUTES) <= documented_required
    assert "gravity" in schema.OPTIONAL_ATTRIBUTES


def test_kind_table_matches_schema(tables):
    rows = tables[KINDS]
    documented = {int(name_of(row["Code"])): name_of(row["Name"]) for row in rows}
    assert documented == dict(zip(schema.KIND_VALUES, schema.KIND_NAMES))
    assert (schema.KIND_FLUID, schema.KIND_BOUNDARY, schema.KIND_TRACER) == (0, 1, 2)


@pytest.mark.parametrize("dimension", [2, 3])
def test_written_file_has_everything_documented(tables, tmp_path, dimension):
    path = tmp_path / f"documented_{dimension}d.nc"
    write_example(path, dimension, parent=True, gravity=True)

    with netCDF4.Dataset(path) as nc:
        for name, row in rows_by_name(tables, ON_DISK).items():
            present = DOC_WHEN[row["When"]] != schema.ONLY_3D or dimension == 3
            assert (name in nc.variables) == present, name
            if not present:
                continue
            var = nc[name]
            assert var.dimensions == dims_of(row["Dims"]), name
            assert getattr(var, "units", None) == units_of(row["Units"], dimension), name
            assert var.long_name, name
        for name in rows_by_name(tables, ATTRIBUTES):
            if name == "static_kinds":  # the compact layout's (tests/solver_tests/test_history_size.py)
                assert name not in nc.ncattrs()
                continue
            assert name in nc.ncattrs(), f"global attribute {name} not written"

    ds = open_history(path)
    for name, row in rows_by_name(tables, PRESENTED).items():
        assert name in ds.variables, name
        assert ds[name].dims == dims_of(row["Dims"]), name
        assert ds[name].attrs.get("units") == units_of(row["Units"], dimension), name
        dtype = DOC_DTYPE.get(row["dtype"], row["dtype"])
        if dtype == schema.PRECISION:
            assert ds[name].dtype == np.float64, name
        elif dtype == "str":
            assert ds[name].dtype.kind == "U", name
        else:
            assert ds[name].dtype == np.dtype(dtype), name


def test_reading_examples_run(tmp_path, monkeypatch):
    """The python examples of data_schema.md run, in order, on a written 2D file."""
    write_example(tmp_path / "dam_break_2d.nc", 2)
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.DOTALL)
    assert len(blocks) >= 3
    namespace = {}
    for block in blocks:
        exec(block, namespace)  # noqa: S102 - the documentation's own examples


def test_every_scene_key_is_recorded(tables):
    """Each key of the top level and of the tables has the one attribute that records it
    (numerics.scheme too, which histories lacked), documented as such; the arrays of
    tables are recorded by the attribute that holds every key."""
    recorded = {}
    for spec in schema.PARAMETER_ATTRIBUTES:
        if spec.scene_key is not None:
            assert spec.scene_key not in recorded, f"{spec.scene_key} recorded twice"
            recorded[spec.scene_key] = spec.name
    expected = set(keys.TOP) | {f"{table}.{key}" for table, section in keys.TABLES.items()
                                for key in section.keys}
    assert set(recorded) - {schema.EVERY_SCENE_KEY} == expected
    assert recorded["numerics.scheme"] == "scheme"
    assert recorded[schema.EVERY_SCENE_KEY] == "scene_full_toml"
    assert keys.ARRAYS, "the arrays of tables are recorded in scene_full_toml alone"
    documented = rows_by_name(tables, ATTRIBUTES)
    for key, name in recorded.items():
        cell = documented[name]["Scene key"]
        assert cell == ("every key" if key == schema.EVERY_SCENE_KEY else f"`{key}`"), name
