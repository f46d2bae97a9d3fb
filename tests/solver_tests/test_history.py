"""Particle-history files: write with HistoryWriter, read back with xarray and netCDF4."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import netCDF4
import numpy as np
import pytest
import xarray as xr

from flowstruct import HistoryFormatError, from_arrays, open_history
from solver.core import schema
from solver.core.history import HistoryWriter

REPO = Path(__file__).resolve().parents[2]
N_PARTICLES = 12
N_FRAMES = 21
BIRTH_FRAME = 5
# Particle rows born at BIRTH_FRAME. Row 0 is among them on purpose: the reader takes
# the frame times from the first particle and must fall back where it is NaN.
BORN_LATE = np.array([0, 5, 7, 8])
# Rows 9 and 10 are walls (kind boundary): static, stored in frame 0 only.
WALLS = np.array([9, 10])
DEATH_FRAME = 14  # row 3 is gone from this frame on
DIES = 3


def example_attrs(dimension, precision="float64", gravity=True):
    """The attrs the solver gives, for a small box."""
    attrs = {
        "scene": "test_box", "kernel": "wendland_c2", "dimension": dimension,
        "spacing": 0.1, "smoothing_length": 0.118, "neighbours": 18.0 if dimension == 2 else 55.0,
        "rho0": 1000.0, "c_s": 20.0, "gamma": 7.0, "alpha": 0.3, "beta": 0.0, "xsph_eps": 0.5,
        "shifting": 0.0, "kernel_gradient_moment": 1.0,
        "viscosity": 1e-6, "background_pressure": 0.0, "clamp_negative_pressure": True,
        "periodic": (True,) + (False,) * (dimension - 1), "domain_lower": (0.0,) * dimension,
        "domain_upper": (1.0,) * dimension, "precision": precision, "dt_mode": "adaptive",
        "code_version": "0.1.0-test", "scene_toml": 'name = "test_box"\nspacing = 0.1\n',
        "resume_step": 12, "resume_vmax": 0.5, "resume_amax": 9.81, "resume_time": 0.1,
        "resume_version": 2, "resume_inlet": (3.0, float("nan")), "resume_inlet_nozzle": (0, 0),
        # The rest of the scene's record (data_schema.md, "Scene key").
        "description": "a small box", "end_time": 1.0, "output_interval": 0.05, "cfl": 0.25,
        "force_factor": 0.25, "viscous_factor": 0.125, "dt": 1e-4, "scheme": "delta",
        "max_steps": 0, "max_density_deviation": float("inf"), "output_layout": "frames",
        "inlet_centre": (0.5,) * dimension, "inlet_direction": (0.0,) * (dimension - 1) + (-1.0,),
        "inlet_diameter": 0.1, "inlet_speed": 1.0, "inlet_close_level": 0.4,
        "inlet_close_time": 2.0, "tracers_radius": 0.05, "tracers_start": 0.5,
        "tracers_core": (0.5,) * dimension, "tracers_core_particle": 3,
        "scene_full_toml": 'dimension = 2\nspacing = 0.1\n',
    }
    if gravity:
        attrs["gravity"] = (0.0,) * (dimension - 1) + (-9.81,)
        attrs["gravity_ramp_time"] = 0.0
    return attrs


def example_frames(dimension, dtype=np.float64):
    """Deterministic frames: (time, position, velocity, density, pressure, exists) each."""
    rng = np.random.default_rng(dimension)
    wall_position = rng.random((WALLS.size, dimension)).astype(dtype)
    frames = []
    for frame in range(N_FRAMES):
        exists = np.ones(N_PARTICLES, dtype=bool)
        if frame < BIRTH_FRAME:
            exists[BORN_LATE] = False
        if frame >= DEATH_FRAME:
            exists[DIES] = False
        position = rng.random((N_PARTICLES, dimension)).astype(dtype)
        velocity = rng.standard_normal((N_PARTICLES, dimension)).astype(dtype)
        position[WALLS], velocity[WALLS] = wall_position, 0.0
        frames.append((
            0.05 * frame,
            position,
            velocity,
            (1000.0 + rng.random(N_PARTICLES)).astype(dtype),
            rng.standard_normal(N_PARTICLES).astype(dtype),
            exists,
        ))
    return frames


def example_energy(k):
    """Frame ``k``'s (made-up) energy budget, by variable name."""
    values = (0.5 * k, 10.0 - k, 0.01 * k, 0.49 * k)
    return dict(zip(schema.ENERGY_VARIABLES, values))


def write_example(path, dimension, precision="float64", parent=True, gravity=True,
                  layout=schema.LAYOUT_FRAMES, energy=True):
    """Write the example history (walls static in the compact layout; with the energy
    budget of :func:`example_energy` unless ``energy`` is False); return the frames
    written."""
    dtype = np.dtype(precision)
    frames = example_frames(dimension, dtype)
    parents = np.full(N_PARTICLES, schema.NO_PARENT)
    parents[BORN_LATE] = 1
    kind = np.full(N_PARTICLES, schema.KIND_FLUID)
    kind[-3:] = schema.KIND_BOUNDARY
    kind[-1] = schema.KIND_TRACER
    with HistoryWriter(
        path,
        particle_id=np.arange(N_PARTICLES) + 100,
        mass=np.linspace(1.0, 2.0, N_PARTICLES),
        kind=kind,
        dimension=dimension,
        attrs=example_attrs(dimension, precision, gravity),
        parent=parents if parent else None,
        layout=layout, static_kinds=schema.STATIC_KINDS, energy=energy,
    ) as writer:
        for k, frame in enumerate(frames):
            writer.write_frame(*frame[:5], exists=frame[5],
                               energy=example_energy(k) if energy else None)
        assert writer.frames_written == N_FRAMES
    return frames


def expected(frames, index):
    """Stack item ``index`` of every frame, NaN where the particle does not exist."""
    rows = []
    for frame in frames:
        values = np.array(frame[index], dtype=np.float64)
        values[~frame[5]] = np.nan
        rows.append(values)
    return np.stack(rows)


@pytest.mark.parametrize("layout", schema.LAYOUTS)
@pytest.mark.parametrize("dimension", [2, 3])
def test_round_trip_eager_lazy_and_netcdf4(tmp_path, dimension, layout):
    path = tmp_path / f"history_{dimension}d.nc"
    frames = write_example(path, dimension, layout=layout)
    compact = layout == schema.LAYOUT_COMPACT

    ds = open_history(path)
    assert dict(ds.sizes) == {"time": N_FRAMES, "particle": N_PARTICLES, "space": dimension}
    assert list(ds["space"].values) == ["x", "y", "z"][:dimension]
    np.testing.assert_array_equal(ds["particle"], np.arange(N_PARTICLES) + 100)
    # The frame times are complete although row 0 is NaN in the first frames.
    np.testing.assert_allclose(ds["time"], [frame[0] for frame in frames])
    np.testing.assert_array_equal(ds["position"], expected(frames, 1))
    np.testing.assert_array_equal(ds["velocity"], expected(frames, 2))
    np.testing.assert_array_equal(ds["density"], expected(frames, 3))
    np.testing.assert_array_equal(ds["pressure"], expected(frames, 4))
    np.testing.assert_allclose(ds["mass"], np.linspace(1.0, 2.0, N_PARTICLES))
    assert ds["kind"].dtype == np.int8
    assert ds["kind"].attrs["flag_meanings"] == "fluid boundary tracer"
    assert ds["parent"].values[BORN_LATE].tolist() == [1] * len(BORN_LATE)
    assert ds["position"].dims == ("time", "particle", "space")
    assert ds["mass"].attrs["units"] == ("kg m-1" if dimension == 2 else "kg")
    assert ds.attrs["featureType"] == "trajectory"
    assert ds.attrs["rho0"] == 1000.0
    assert ds.attrs["clamp_negative_pressure"] == 1
    assert list(ds.attrs["periodic"]) == [1] + [0] * (dimension - 1)
    assert isinstance(ds["position"].data, np.ndarray)
    for name in schema.ENERGY_VARIABLES:  # the energy budget: a time series
        assert ds[name].dims == ("time",)
        assert ds[name].attrs["units"] == ("J m-1" if dimension == 2 else "J")
        np.testing.assert_array_equal(ds[name], [example_energy(k)[name]
                                                 for k in range(N_FRAMES)])

    lazy = open_history(path, chunks={"time": 1})
    try:
        assert lazy["position"].chunks is not None
        assert lazy["position"].data.chunksize == (1, N_PARTICLES, 1)
        assert lazy["density"].chunks is not None
        xr.testing.assert_identical(lazy.compute(), ds)
    finally:
        lazy.close()

    with netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)  # NaN fill values come back as NaN, not masked
        assert nc.dimensions["obs"].isunlimited()
        assert len(nc.dimensions["obs"]) == N_FRAMES
        assert ("z" in nc.variables) == (dimension == 3)
        stored_x = expected(frames, 1)[:, :, 0]
        if compact:
            stored_x[1:, WALLS] = np.nan  # static: frame 0 only
        np.testing.assert_array_equal(nc["x"][:], stored_x)
        np.testing.assert_array_equal(nc["density"][:], expected(frames, 3))
        assert nc["trajectory"].cf_role == "trajectory_id"
        if compact:  # one time per frame, whoever exists in it
            assert nc["time"].dimensions == ("obs",)
            np.testing.assert_array_equal(nc["time"][:], [frame[0] for frame in frames])
        else:
            assert np.isnan(nc["time"][:][:BIRTH_FRAME, BORN_LATE]).all()
        assert nc["kind"][:].tolist() == [0] * 9 + [1, 1, 2]
        # Compressed, chunked by frame and checksummed by default; a series along obs
        # alone (rewritten in place at each frame, so a killed run leaves it readable) is
        # checksummed only.
        for name in nc.variables:
            filters = nc[name].filters()
            compressed = nc[name].dimensions != ("obs",)
            assert filters["fletcher32"], name
            assert filters["zlib"] == filters["shuffle"] == compressed, name
        assert nc["density"].chunking() == [1, N_PARTICLES]


def test_nan_fill_where_particle_does_not_exist(tmp_path):
    path = tmp_path / "fill.nc"
    write_example(path, 3)
    ds = open_history(path)
    present = np.isfinite(ds["density"].values)
    expected_present = np.ones((N_FRAMES, N_PARTICLES), dtype=bool)
    expected_present[:BIRTH_FRAME, BORN_LATE] = False
    expected_present[DEATH_FRAME:, DIES] = False
    np.testing.assert_array_equal(present, expected_present)
    for name in ("position", "velocity"):
        np.testing.assert_array_equal(
            np.isfinite(ds[name].values), np.repeat(expected_present[:, :, None], 3, axis=2)
        )
    np.testing.assert_array_equal(np.isfinite(ds["pressure"].values), expected_present)
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)
        np.testing.assert_array_equal(np.isfinite(nc["density"][:]), expected_present)
        np.testing.assert_array_equal(np.isfinite(nc["time"][:]), expected_present)


def test_float32_is_stored_as_float32(tmp_path):
    path = tmp_path / "single.nc"
    frames = write_example(path, 2, precision="float32")
    with netCDF4.Dataset(path) as nc:
        for name in ("x", "y", "vx", "vy", "density", "pressure", "mass"):
            assert nc[name].dtype == np.float32, name
        assert nc["time"].dtype == np.float64
    ds = open_history(path)
    assert ds["position"].dtype == np.float32
    assert ds["density"].dtype == np.float32
    assert ds.attrs["precision"] == "float32"
    np.testing.assert_array_equal(ds["density"], expected(frames, 3).astype(np.float32))


def test_compression_and_explicit_dtype(tmp_path):
    path = tmp_path / "compressed.nc"
    frames = example_frames(2, np.float32)
    attrs = example_attrs(2, precision="float32")
    with HistoryWriter(
        path, particle_id=np.arange(N_PARTICLES), mass=np.ones(N_PARTICLES),
        kind=np.zeros(N_PARTICLES, dtype=np.int8), dimension=2, attrs=attrs,
        dtype=np.float32, compression="zstd", chunk_frames=2, chunk_particles=5,
    ) as writer:
        for frame in frames:
            writer.write_frame(*frame[:5], exists=frame[5])
    with netCDF4.Dataset(path) as nc:
        assert nc["density"].filters()["zstd"]
        assert nc["density"].chunking() == [2, 5]
        assert nc["density"].dtype == np.float32
    ds = open_history(path)
    np.testing.assert_array_equal(ds["density"], expected(frames, 3).astype(np.float32))


def test_no_parent_and_no_gravity(tmp_path):
    path = tmp_path / "plain.nc"
    write_example(path, 2, parent=False, gravity=False)
    ds = open_history(path)
    assert "parent" not in ds
    assert "gravity" not in ds.attrs
    with netCDF4.Dataset(path) as nc:
        assert "parent" not in nc.variables


def test_lazy_chunks_use_presented_dimension_names(tmp_path):
    path = tmp_path / "chunks.nc"
    write_example(path, 3)
    ds = open_history(path, chunks={"time": 5, "particle": 4})
    try:
        assert ds["position"].chunks == ((5, 5, 5, 5, 1), (4, 4, 4), (1, 1, 1))
        assert ds["mass"].chunks == ((4, 4, 4),)
    finally:
        ds.close()
    with pytest.raises(ValueError, match="unknown dimension 'obs'"):
        open_history(path, chunks={"obs": 1})


def test_interrupted_writer_leaves_readable_file(tmp_path):
    """A process killed after 3 frames (no close) leaves a file with those 3 frames."""
    path = tmp_path / "killed.nc"
    script = textwrap.dedent(f"""
        import os
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import numpy as np
        from test_history import example_attrs, example_frames
        from solver.core.history import HistoryWriter

        writer = HistoryWriter(
            {str(path)!r}, particle_id=np.arange(12), mass=np.ones(12),
            kind=np.zeros(12, dtype=np.int8), dimension=2, attrs=example_attrs(2),
        )
        for frame in example_frames(2)[:3]:
            writer.write_frame(*frame[:5], exists=frame[5])
        os._exit(1)  # like a kill: no close, no flush, no atexit
    """)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    result = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True,
        check=False,
    )
    assert result.returncode == 1, result.stderr
    ds = open_history(path)
    assert ds.sizes["time"] == 3
    np.testing.assert_allclose(ds["time"], [0.0, 0.05, 0.1])
    np.testing.assert_array_equal(ds["density"], expected(example_frames(2)[:3], 3))


KILLED_WRITER = """
import sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_history import example_attrs
from solver.core.history import HistoryWriter

n = 200
writer = HistoryWriter({path!r}, particle_id=np.arange(n), mass=np.ones(n),
                       kind=np.zeros(n, dtype=np.int8), dimension=2,
                       attrs=example_attrs(2), energy=True)
rng = np.random.default_rng(0)
for k in range(1, 10**9):
    x = rng.random((n, 2))
    writer.write_frame(0.01 * k, x, x, rng.random(n), rng.random(n),
                       energy={{"kinetic_energy": float(k)}})
"""


def test_a_writer_killed_while_writing_frames_leaves_every_frame_readable(tmp_path):
    """SIGKILL at random moments of a writer that writes frames as fast as it can: the
    file reads whole, time and energy included, up to its last synced frame.

    The 1-D series along obs (time, the energy budget) are rewritten in place at every
    frame; compressed, they changed size and a kill inside the frame's sync left an index
    pointing at stale bytes: 32 of 150 such kills gave a checksum error on reading time
    (solver.core.history._rewritten_in_place). Eight kills miss that bug with probability
    0.8^8 = 0.17; each takes about two seconds. About one kill in six lands inside a
    frame, whose fields then lack their time: that frame is not read (the next test).
    """
    import random
    import signal
    import time

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    delays = random.Random(20261222).sample(range(300, 1300), 8)
    for k, delay_ms in enumerate(delays):
        path = tmp_path / f"killed_{k}.nc"
        script = KILLED_WRITER.format(tests=str(Path(__file__).parent), path=str(path))
        proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, env=env)
        deadline = time.time() + 120
        while not path.exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.01)
        time.sleep(delay_ms / 1000)
        assert proc.poll() is None, "the writer ended before it was killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        ds = open_history(path)
        frames = ds.sizes["time"]
        np.testing.assert_allclose(ds["time"].values, 0.01 * np.arange(1, frames + 1))
        np.testing.assert_array_equal(ds["kinetic_energy"].values, np.arange(1, frames + 1))
        assert np.isfinite(ds["density"].values).all(), (k, delay_ms)


def test_a_frame_without_its_time_is_not_read(tmp_path):
    """A writer killed between a frame's two syncs leaves its fields and energy on disk
    but not its time (HistoryWriter.write_frame): open_history drops that frame with a
    warning, and an appending writer writes its slot again."""
    import netCDF4

    from solver.core import layout

    path = tmp_path / "interrupted.nc"
    n = 20
    writer = HistoryWriter(path, particle_id=np.arange(n), mass=np.ones(n),
                           kind=np.zeros(n, dtype=np.int8), dimension=2,
                           attrs=example_attrs(2), energy=True)
    x = np.linspace(0.1, 0.9, 2 * n).reshape(n, 2)
    for k in (1, 2):
        writer.write_frame(0.01 * k, x, x, np.ones(n), np.ones(n),
                           energy={"kinetic_energy": float(k)})
    writer.close()
    with netCDF4.Dataset(path, "a") as nc:  # the first half of a third frame
        nc["density"][2, :] = 5.0
        nc["kinetic_energy"][2] = 3.0
    with netCDF4.Dataset(path) as nc:
        assert nc.dimensions["obs"].size == 3
        assert layout.complete_frames(nc) == 2
    with pytest.warns(RuntimeWarning, match="2 complete frame"):
        ds = open_history(path)
    np.testing.assert_array_equal(ds["time"].values, [0.01, 0.02])
    np.testing.assert_array_equal(ds["kinetic_energy"].values, [1.0, 2.0])

    writer = HistoryWriter.reopen(path)
    assert writer.frames_written == 2
    writer.write_frame(0.03, x, x, np.full(n, 2.0), np.ones(n),
                       energy={"kinetic_energy": 4.0})
    writer.close()
    ds = open_history(path)
    np.testing.assert_array_equal(ds["time"].values, [0.01, 0.02, 0.03])
    np.testing.assert_array_equal(ds["kinetic_energy"].values, [1.0, 2.0, 4.0])
    np.testing.assert_array_equal(ds["density"].values[-1], 2.0)


def test_writer_refuses_bad_input(tmp_path):
    path = tmp_path / "bad.nc"
    attrs = example_attrs(2)
    del attrs["c_s"]
    common = {"particle_id": np.arange(4), "mass": np.ones(4), "kind": np.zeros(4, dtype=int)}
    with pytest.raises(ValueError, match="c_s"):
        HistoryWriter(path, dimension=2, attrs=attrs, **common)
    with pytest.raises(ValueError, match="kind has unknown code"):
        HistoryWriter(path, dimension=2, attrs=example_attrs(2), **{**common, "kind": [0, 7, 0, 0]})
    with pytest.raises(ValueError, match="contradicts"):
        HistoryWriter(path, dimension=3, attrs=example_attrs(2), **common)
    with HistoryWriter(path, dimension=2, attrs=example_attrs(2), **common) as writer:
        with pytest.raises(ValueError, match=r"position must have shape \(4, 2\)"):
            writer.write_frame(0.0, np.zeros((4, 3)), np.zeros((4, 2)), np.ones(4), np.ones(4))
        writer.write_frame(0.0, np.zeros((4, 2)), np.zeros((4, 2)), np.ones(4), np.ones(4))
        with pytest.raises(ValueError, match="must increase"):
            writer.write_frame(0.0, np.zeros((4, 2)), np.zeros((4, 2)), np.ones(4), np.ones(4))
    with pytest.raises(RuntimeError, match="closed"):
        writer.write_frame(1.0, np.zeros((4, 2)), np.zeros((4, 2)), np.ones(4), np.ones(4))


@pytest.mark.parametrize("change, message", [
    ({"particle_id": [0, 1, 1, 2]}, "repeated ids"),
    ({"particle_id": np.zeros((2, 2), dtype=int)}, "non-empty 1-D"),
    ({"particle_id": np.arange(4.0)}, "must be integers"),
    ({"mass": np.ones(3)}, r"mass must have shape \(4,\)"),
    ({"kind": [0, 0, 9, 0]}, "unknown code"),
    ({"parent": [-1, 0]}, r"parent must have shape \(4,\)"),
    ({"dimension": 4}, "dimension must be 2 or 3"),
    ({"dtype": "float16"}, "float32 or float64"),
])
def test_writer_checks_everything_before_creating_the_file(tmp_path, change, message):
    path = tmp_path / "never.nc"
    arguments = {"particle_id": np.arange(4), "mass": np.ones(4), "kind": np.zeros(4, dtype=int),
                 "dimension": 2, "attrs": example_attrs(2), **change}
    if "dtype" in change:
        arguments["attrs"] = {k: v for k, v in arguments["attrs"].items() if k != "precision"}
    with pytest.raises(ValueError, match=message):
        HistoryWriter(path, **arguments)
    assert not path.exists()


# -- refused files ------------------------------------------------------------------------


@pytest.fixture
def valid_file(tmp_path):
    path = tmp_path / "valid.nc"
    write_example(path, 3)
    return path


def test_refuses_missing_variable(valid_file):
    with netCDF4.Dataset(valid_file, "a") as nc:
        nc.renameVariable("pressure", "p")
    with pytest.raises(HistoryFormatError, match="missing variable 'pressure'") as info:
        open_history(valid_file)
    assert str(valid_file) in str(info.value)


def test_refuses_wrong_dims(tmp_path):
    path = tmp_path / "wrong_dims.nc"
    write_example(path, 2)
    with netCDF4.Dataset(path, "a") as nc:
        nc.renameDimension("obs", "frame")
    with pytest.raises(HistoryFormatError, match=r"'density' has dims \('frame', 'trajectory'\)"):
        open_history(path)


def test_refuses_wrong_feature_type(valid_file):
    with netCDF4.Dataset(valid_file, "a") as nc:
        nc.featureType = "point"
    with pytest.raises(HistoryFormatError, match="featureType is 'point'") as info:
        open_history(valid_file)
    assert str(valid_file) in str(info.value)


def test_refuses_missing_attribute(valid_file):
    with netCDF4.Dataset(valid_file, "a") as nc:
        nc.delncattr("rho0")
        nc.delncattr("scene_toml")
    with pytest.raises(HistoryFormatError, match="missing global attribute.*rho0, scene_toml"):
        open_history(valid_file)


def test_refuses_wrong_units(valid_file):
    with netCDF4.Dataset(valid_file, "a") as nc:
        nc["time"].units = "seconds"
    with pytest.raises(HistoryFormatError, match="'time' has units 'seconds'"):
        open_history(valid_file)


def test_refuses_non_netcdf_and_missing_files(tmp_path):
    path = tmp_path / "text.nc"
    path.write_text("not a netCDF file\n")
    with pytest.raises(HistoryFormatError, match="text.nc"):
        open_history(path)
    with pytest.raises(FileNotFoundError, match="nowhere.nc"):
        open_history(tmp_path / "nowhere.nc")


# -- from_arrays ---------------------------------------------------------------------------


def test_from_arrays_one_frame():
    rng = np.random.default_rng(0)
    position = rng.random((6, 2))
    ds = from_arrays(position, np.zeros((6, 2)), 0.01, np.full(6, 1000.0), 0.012, rho0=1000.0)
    assert dict(ds.sizes) == {"time": 1, "particle": 6, "space": 2}
    np.testing.assert_array_equal(ds["position"].isel(time=0), position)
    np.testing.assert_array_equal(ds["mass"], np.full(6, 0.01))
    assert np.isnan(ds["pressure"]).all()
    assert ds["kind"].values.tolist() == [schema.KIND_FLUID] * 6
    assert ds.attrs["smoothing_length"] == 0.012
    assert ds.attrs["kernel"] == "wendland_c2"
    assert ds.attrs["dimension"] == 2
    assert ds.attrs["rho0"] == 1000.0
    assert ds["time"].values.tolist() == [0.0]


def test_from_arrays_many_frames_matches_open_history(tmp_path):
    path = tmp_path / "history.nc"
    frames = write_example(path, 3, parent=False)
    from_file = open_history(path)
    built = from_arrays(
        expected(frames, 1),
        expected(frames, 2),
        from_file["mass"].values,
        expected(frames, 3),
        0.118,
        pressure=expected(frames, 4),
        time=[frame[0] for frame in frames],
        kind=from_file["kind"].values,
        particle=from_file["particle"].values,
        kernel="wendland_c2",
        energy={name: from_file[name].values for name in schema.ENERGY_VARIABLES},
    )
    # Same structure: variables, dims, coordinates, dtypes and variable attributes.
    assert set(built.variables) == set(from_file.variables)
    for name, variable in from_file.variables.items():
        assert built[name].dims == variable.dims, name
        assert built[name].dtype == variable.dtype, name
        assert built[name].attrs.keys() == variable.attrs.keys(), name
    xr.testing.assert_equal(built, from_file)
    for key in ("smoothing_length", "kernel", "dimension", "precision"):
        assert built.attrs[key] == from_file.attrs[key], key


def test_from_arrays_refuses_bad_shapes():
    with pytest.raises(ValueError, match="velocity must have shape"):
        from_arrays(np.zeros((4, 2)), np.zeros((4, 3)), 1.0, np.ones(4), 0.1)
    with pytest.raises(ValueError, match="length 2 or 3"):
        from_arrays(np.zeros((4, 4)), np.zeros((4, 4)), 1.0, np.ones(4), 0.1)
    with pytest.raises(ValueError, match="smoothing_length"):
        from_arrays(np.zeros((4, 2)), np.zeros((4, 2)), 1.0, np.ones(4), np.ones(4))


def test_energy_budget_is_optional(tmp_path):
    """A history without the energy budget (older files, other codes') opens without it;
    one with only part of it is refused; energy for a file without it is refused."""
    path = tmp_path / "no_energy.nc"
    write_example(path, 2, energy=False)
    ds = open_history(path)
    assert not set(schema.ENERGY_VARIABLES) & set(ds.variables)
    legacy = open_history(Path(__file__).resolve().parents[1] / "data" / "legacy_dam_break_2d.nc")
    assert not set(schema.ENERGY_VARIABLES) & set(legacy.variables)

    with netCDF4.Dataset(path, "a") as nc:
        nc.createVariable("kinetic_energy", "f8", ("obs",)).units = "J m-1"
    with pytest.raises(HistoryFormatError, match="potential_energy"):
        open_history(path)

    frames = example_frames(2)
    with HistoryWriter(tmp_path / "refused.nc", particle_id=np.arange(N_PARTICLES),
                       mass=np.ones(N_PARTICLES), kind=np.zeros(N_PARTICLES, np.int8),
                       dimension=2, attrs=example_attrs(2)) as writer, \
            pytest.raises(ValueError, match="without the energy budget"):
        writer.write_frame(*frames[0][:5], exists=frames[0][5], energy=example_energy(0))


def test_energy_budget_appended_and_added(tmp_path):
    """A reopened file appends the budget; one without it gets it (NaN in its frames)."""
    path = tmp_path / "energy.nc"
    frames = write_example(path, 2, layout=schema.LAYOUT_COMPACT)
    writer = HistoryWriter.reopen(path)
    assert writer.energy
    assert writer.read_frame(0).energy == example_energy(0)
    last = frames[-1]
    writer.write_frame(last[0] + 1.0, *last[1:5], exists=last[5], energy={"kinetic_energy": 7.0})
    writer.close()
    ds = open_history(path)
    assert ds.kinetic_energy.values[-1] == 7.0 and np.isnan(ds.dissipated_energy.values[-1])

    path = tmp_path / "old.nc"
    write_example(path, 2, energy=False)
    with HistoryWriter.reopen(path) as writer:
        assert not writer.energy and writer.read_frame(0).energy is None
        writer.add_energy()
        writer.set_energy(1, example_energy(1))
        with pytest.raises(ValueError, match="unknown energy"):
            writer.set_energy(0, {"energy": 1.0})
    ds = open_history(path)
    assert ds.kinetic_energy.values[1] == 0.5 and np.isnan(ds.kinetic_energy.values[0])
