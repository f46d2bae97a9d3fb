"""flowstruct.export.xdmf.write_xdmf: an XDMF view of a history that points into its HDF5
datasets (nothing copied). Every DataItem is resolved here with h5py and compared with the
history as open_history reads it: the walls of a compact history (stored in frame 0 only)
shown in every frame, the frames layout as one grid per frame.

The histories are the solver's own (solver.core.history.HistoryWriter), 2D, 6 fluid
particles and 3 walls (kind 1, static in the compact layout), 3 frames.
"""

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

import flowstruct
from flowstruct.export.xdmf import column_runs, write_xdmf
from solver.core import schema
from solver.core.history import HistoryWriter
from solver.core.output_guard import OutputExistsError

LEGACY = Path(__file__).resolve().parents[2] / "data" / "legacy_dam_break_2d.nc"
KIND = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], dtype=np.int8)  # walls in the middle columns
N, TIMES = KIND.size, (0.0, 0.1, 0.2)


def _frame(k, kind=KIND):
    x = np.stack([np.linspace(0.1, 0.9, N), np.full(N, 0.5)], -1)
    x[kind == 1, 1] = 0.05
    x[kind == 0] += 0.01 * k
    v = np.zeros((N, 2))
    v[kind == 0] = (0.1, -0.05 * k)
    return x, v, np.full(N, 1000.0 + k), np.arange(N) + 100.0 * k


def write(path, layout=schema.LAYOUT_COMPACT, kind=KIND, dtype="float64"):
    attrs = {
        "scene": "xdmf", "kernel": "wendland_c2", "dimension": 2, "spacing": 0.1,
        "smoothing_length": 0.13, "neighbours": 20.0, "rho0": 1000.0, "c_s": 10.0,
        "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.0, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False), "domain_lower": (0.0, 0.0), "domain_upper": (1.0, 1.0),
        "precision": dtype, "code_version": "test", "scene_toml": "",
    }
    with HistoryWriter(path, particle_id=np.arange(N), mass=np.ones(N), kind=kind,
                       dimension=2, attrs=attrs, layout=layout,
                       static_kinds=schema.STATIC_KINDS) as writer:
        for k, t in enumerate(TIMES):
            writer.write_frame(t, *_frame(k, kind))
    return path


def _resolve(item, folder):
    """The values an XDMF DataItem names: a HyperSlab of an HDF5 dataset, or JOIN."""
    if item.get("ItemType") == "HyperSlab":
        r0, c0, _, _, nr, nc = map(int, item[0].text.split())
        name, _, dataset = item[1].text.partition(":")
        with h5py.File(folder / name) as f:
            return f[dataset.lstrip("/")][r0:r0 + nr, c0:c0 + nc].ravel()
    assert item.get("ItemType") == "Function" and item.get("Function").startswith("JOIN(")
    return np.stack([_resolve(child, folder) for child in item], axis=1)


def _grids(frame):
    return frame.findall("Grid") if frame.get("GridType") == "Collection" else [frame]


def _frame_values(frame, folder):
    """(position, velocity, density, pressure) of one XDMF frame, its grids joined."""
    parts = {"position": [], "velocity": [], "density": [], "pressure": []}
    for grid in _grids(frame):
        parts["position"].append(np.stack(
            [_resolve(i, folder) for i in grid.find("Geometry").findall("DataItem")], axis=1))
        for attribute in grid.findall("Attribute"):
            parts[attribute.get("Name")].append(_resolve(attribute.find("DataItem"), folder))
        assert int(grid.find("Topology").get("NumberOfElements")) == len(parts["position"][-1])
    return {name: np.concatenate(values) for name, values in parts.items()}


@pytest.mark.parametrize("layout", [schema.LAYOUT_COMPACT, schema.LAYOUT_FRAMES])
def test_every_frame_resolves_to_the_history(tmp_path, layout):
    history = write(tmp_path / "h.nc", layout)
    xdmf = write_xdmf(history)
    assert xdmf == tmp_path / "h.xdmf"
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    assert [float(f.find("Time").get("Value")) for f in frames] == list(TIMES)
    ds = flowstruct.open_history(history)
    for k, frame in enumerate(frames):
        values = _frame_values(frame, tmp_path)
        for name in values:
            np.testing.assert_array_equal(values[name], ds[name].values[k])
        assert np.isfinite(values["position"]).all()  # the walls shown in every frame
    grid = _grids(frames[2])
    if layout == schema.LAYOUT_COMPACT:
        # Three runs of columns: fluid, walls (frame 0's row), fluid.
        assert [g.get("Name") for g in grid] == ["particles_0", "walls_1", "particles_2"]
        rows = [int(i[0].text.split()[0]) for i in grid[1].iter("DataItem")
                if i.get("ItemType") == "HyperSlab"]
        assert rows == [0, 0, 2, 2, 0, 0]  # x, y at row 0; density, pressure at 2; vx, vy at 0
    else:
        assert len(grid) == 1 and grid[0].get("GridType") == "Uniform"
    assert grid[0].find("Geometry").get("GeometryType") == "X_Y"


def test_a_legacy_history_is_one_grid_per_frame_at_its_times(tmp_path):
    # The legacy layout (tests/data/README.md): time(obs, trajectory), walls in every frame.
    xdmf = write_xdmf(LEGACY, tmp_path / "legacy.xdmf")
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    ds = flowstruct.open_history(LEGACY)
    assert [float(f.find("Time").get("Value")) for f in frames] == ds.time.values.tolist()
    assert all(f.get("GridType") == "Uniform" for f in frames)
    values = _frame_values(frames[2], tmp_path)
    np.testing.assert_array_equal(values["position"], ds.position.values[2])
    np.testing.assert_array_equal(values["velocity"], ds.velocity.values[2])


def test_the_precision_is_the_files(tmp_path):
    xdmf = write_xdmf(write(tmp_path / "f32.nc", dtype="float32"), tmp_path / "v.xdmf")
    precision = {i.text.split(":/")[1]: i.get("Precision")
                 for i in ET.parse(xdmf).getroot().iter("DataItem") if i.get("Format") == "HDF"}
    assert precision == {"x": "4", "y": "4", "vx": "4", "vy": "4", "density": "4",
                         "pressure": "4"}


def test_column_runs():
    assert column_runs([]) == []
    assert column_runs([False, False, True, True, False]) == [
        (0, 2, False), (2, 4, True), (4, 5, False)]
    assert column_runs([True]) == [(0, 1, True)]


def test_scattered_walls_fall_back_to_one_grid_per_frame(tmp_path):
    scattered = np.array([0, 1] * 4 + [0], dtype=np.int8)  # 9 runs of columns
    history = write(tmp_path / "s.nc", kind=scattered)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("flowstruct.export.xdmf.MAX_RUNS", 4)
        with pytest.warns(UserWarning, match=r"s\.nc: the static particles' columns form 9 "
                                             r"runs \(more than 4\)"):
            xdmf = write_xdmf(history)
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    assert all(f.get("GridType") == "Uniform" for f in frames)
    values = _frame_values(frames[1], tmp_path)
    assert np.isnan(values["position"][scattered == 1]).all()  # walls in frame 0 only


def test_a_name_with_markup_characters_is_escaped(tmp_path):
    folder = tmp_path / "a&b"
    folder.mkdir()
    history = write(folder / 'run "1" <x>.nc')
    xdmf = write_xdmf(history, tmp_path / "view.xdmf")
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    np.testing.assert_array_equal(_frame_values(frames[0], tmp_path)["pressure"],
                                  _frame(0)[3])


def test_what_is_no_history_and_existing_files_are_refused(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros((1, 2))
    with pytest.raises(ValueError, match=r"other\.h5: not a particle history"):
        write_xdmf(other)
    history = write(tmp_path / "h.nc")
    (tmp_path / "h.xdmf").write_text("keep")
    with pytest.raises(OutputExistsError):
        write_xdmf(history, overwrite=False)
    assert (tmp_path / "h.xdmf").read_text() == "keep"
