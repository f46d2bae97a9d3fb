"""History size and layout: the default dam_break_3d meets the size target, every field
reads back as the solver gave it, legacy files still open, and a lazy open reads no frame
it does not need."""

import shutil
from pathlib import Path

import h5py
import netCDF4
import numpy as np
import pytest
from test_history import N_FRAMES, WALLS, example_attrs, example_frames, expected, write_example

import solver
from flowstruct import HistoryFormatError, open_history
from solver.core import layout, schema
from solver.core.history import HistoryWriter
from solver.scene import load_scene

DATA = Path(__file__).resolve().parents[1] / "data"
LEGACY = DATA / "legacy_dam_break_2d.nc"

#: The issue's target: bytes per fluid particle-frame of the default scene, float64.
TARGET_BYTES_PER_FLUID_PARTICLE_FRAME = 48.0


@pytest.fixture(scope="module", params=schema.LAYOUTS)
def dam_break_3d(tmp_path_factory, request):
    """A small default-like dam_break_3d run (the scene's output interval and precision,
    coarser spacing, 3 frames), in each layout: its history and every frame the solver
    gave the writer."""
    given = []
    original = HistoryWriter.write_frame

    def recording(self, time, position, velocity, density, pressure, exists=None,
                  energy=None):
        given.append((time, *(np.array(a, dtype=np.float64, copy=True)
                              for a in (position, velocity, density, pressure))))
        return original(self, time, position, velocity, density, pressure, exists, energy)

    patch = pytest.MonkeyPatch()
    request.addfinalizer(patch.undo)
    patch.setattr(HistoryWriter, "write_frame", recording)
    path = tmp_path_factory.mktemp("dam_break_3d") / "dam_break_3d.nc"
    scene = load_scene("dam_break_3d", overrides={"spacing": 0.1, "end_time": 0.04,
                                                  "output.layout": request.param})
    solver.run(scene, path, progress=False)
    patch.undo()
    return path, given


#: Per layout, the bound on this small run. Its spacing (0.1 m) has more walls per fluid
#: particle than 0.08 m (their per-frame density and pressure weigh more) and its frames
#: are early (the fluid nearly at rest compresses better); measured: compact 43.7 here and
#: 46.5 at spacing 0.08 m over 21 frames, frames 46.6 here and 49.5 there
#: (benchmarks/history_size.py, data_schema.md), before the energy budget. With it (four
#: series along obs, uncompressed so that a killed run leaves them readable, in chunks of
#: 32 frames: about 1 KB, a third of a byte per fluid particle-frame over these 3 frames)
#: compact 45.6 and frames 48.5 here. The compact layout is held to the target itself; the
#: frames layout, which misses it (the walls' positions in every frame), to 5% above its
#: measured 48.5 against regressions. (Measured at zlib level 1; the writer's level 4 since
#: the dam break's alpha = 0.01 stores these frames a little smaller.)
SIZE_BOUND = {schema.LAYOUT_COMPACT: TARGET_BYTES_PER_FLUID_PARTICLE_FRAME,
              schema.LAYOUT_FRAMES: 1.05 * 48.5}


def test_history_size_per_fluid_particle_frame(dam_break_3d):
    path, given = dam_break_3d
    with netCDF4.Dataset(path) as nc:
        n_fluid = int(np.sum(nc["kind"][:] == schema.KIND_FLUID))
        n_frames = nc.dimensions["obs"].size
        assert nc["density"].dtype == np.float64 and nc["x"].dtype == np.float64
        layout_name = schema.LAYOUT_FRAMES if nc["time"].ndim == 2 else schema.LAYOUT_COMPACT
    per_fluid_frame = path.stat().st_size / (n_frames * n_fluid)
    assert per_fluid_frame <= SIZE_BOUND[layout_name]
    assert n_frames == len(given) == 3


def test_every_field_reads_back_as_the_solver_gave_it(dam_break_3d):
    path, given = dam_break_3d
    ds = open_history(path)
    np.testing.assert_array_equal(ds.time.values, [frame[0] for frame in given])
    for name, index in (("position", 1), ("velocity", 2), ("density", 3), ("pressure", 4)):
        assert ds[name].dtype == np.float64, name
        # Exactly: lossless compression, walls' static values filled in from frame 0.
        np.testing.assert_array_equal(ds[name].values, np.stack([f[index] for f in given]),
                                      err_msg=name)
    walls = ds.kind.values == schema.KIND_BOUNDARY
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)
        if nc["time"].ndim == 2:  # the frames layout: every value of every frame
            assert np.isfinite(nc["x"][:, walls]).all()
            return
        assert np.atleast_1d(nc.static_kinds).tolist() == [schema.KIND_BOUNDARY]
        assert nc["time"].dimensions == ("obs",)
        # Written once: frame 0 only.
        assert np.isfinite(nc["x"][0, walls]).all() and np.isnan(nc["x"][1:, walls]).all()
        assert np.isfinite(nc["density"][:, walls]).all()  # changes: every frame


def test_output_precision_float32_stores_fields_as_float32(tmp_path):
    path = tmp_path / "float32.nc"
    scene = load_scene("dam_break_2d", overrides={"spacing": 0.2, "wall.0.layers": 2,
                                                  "end_time": 0.02,
                                                  "output.precision": "float32"})
    solver.run(scene, path, progress=False)
    with netCDF4.Dataset(path) as nc:
        assert nc.output_precision == "float32" and nc.precision == "float64"
        for name in ("vx", "vy", "density", "pressure"):
            assert nc[name].dtype == np.float32, name
        for name in ("x", "y", "mass", "time"):
            assert nc[name].dtype == np.float64, name
    assert open_history(path).velocity.dtype == np.float32


def test_legacy_history_still_opens(tmp_path):
    with netCDF4.Dataset(LEGACY) as nc:
        assert nc["time"].dimensions == ("obs", "trajectory")  # the legacy layout
        assert "static_kinds" not in nc.ncattrs()
    eager = open_history(LEGACY)
    np.testing.assert_allclose(eager.time.values, [0.0, 0.02, 0.04])
    assert np.isfinite(eager.position.values).all()
    lazy = open_history(LEGACY, chunks={"time": 1})
    try:
        np.testing.assert_array_equal(lazy.position.values, eager.position.values)
        np.testing.assert_array_equal(lazy.density.values, eager.density.values)
    finally:
        lazy.close()
    with netCDF4.Dataset(LEGACY) as nc:
        frame = layout.read_frame(nc, 2, 2)
    np.testing.assert_array_equal(frame.position, eager.position.values[2])
    assert frame.time == eager.time.values[2]


def test_legacy_history_is_appended_in_its_own_layout(tmp_path):
    path = tmp_path / "legacy.nc"
    shutil.copyfile(LEGACY, path)
    before = open_history(path)
    with HistoryWriter.reopen(path) as writer:
        last = before.isel(time=-1)
        writer.write_frame(0.06, last.position.values, last.velocity.values,
                           last.density.values, last.pressure.values)
    after = open_history(path)
    np.testing.assert_allclose(after.time.values, [0.0, 0.02, 0.04, 0.06])
    np.testing.assert_array_equal(after.position.values[3], before.position.values[2])
    with netCDF4.Dataset(path) as nc:
        assert nc["time"].dimensions == ("obs", "trajectory")


def _damage_chunk(path, name, frame):
    """Flip bytes inside the stored chunk of ``name`` that holds ``frame``."""
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info_by_coord((frame, 0))
    with open(path, "r+b") as raw:
        raw.seek(info.byte_offset + info.size // 2)
        raw.write(b"\xff\x00\xff\x00")


@pytest.mark.parametrize("name", ["density", "x"])  # x: walls filled in from frame 0
def test_lazy_open_reads_no_middle_frame(tmp_path, name):
    path = tmp_path / "damaged.nc"
    frames = write_example(path, 3, layout=schema.LAYOUT_COMPACT)
    damaged = N_FRAMES // 2
    _damage_chunk(path, name, damaged)
    # Opening lazily reads the first and last frames only: the damage is not seen yet.
    ds = open_history(path, chunks={"time": 1})
    try:
        np.testing.assert_array_equal(ds.position.isel(time=1).values, expected(frames, 1)[1])
        with pytest.raises(HistoryFormatError, match="checksum|cannot be read"):
            ds.density.isel(time=damaged).values if name == "density" else \
                ds.position.isel(time=damaged).values
    finally:
        ds.close()
    with pytest.raises(HistoryFormatError, match="checksum|cannot be read"):
        open_history(path)  # eager: every frame read at open


def test_static_rule_refuses_moving_or_missing_walls(tmp_path):
    _, position, velocity, density, pressure, _ = example_frames(2)[0]
    writer = HistoryWriter(tmp_path / "bad.nc", particle_id=np.arange(position.shape[0]),
                           mass=np.ones(position.shape[0]),
                           kind=np.isin(np.arange(position.shape[0]), WALLS).astype(np.int8),
                           dimension=2, attrs=example_attrs(2),
                           layout=schema.LAYOUT_COMPACT, static_kinds=schema.STATIC_KINDS)
    with writer:
        writer.write_frame(0.0, position, velocity, density, pressure)
        moved = position.copy()
        moved[WALLS[0]] += 1e-12
        with pytest.raises(ValueError, match="static particle .* moved"):
            writer.write_frame(0.1, moved, velocity, density, pressure)
        gone = np.ones(position.shape[0], dtype=bool)
        gone[WALLS[0]] = False
        with pytest.raises(ValueError, match="must exist in every frame"):
            writer.write_frame(0.1, position, velocity, density, pressure, exists=gone)

