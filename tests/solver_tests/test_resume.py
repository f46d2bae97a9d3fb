"""--resume (solver.resume): a history continued from its last frame has the frames of the
uninterrupted run, to 1e-9 of the spacing; what cannot be resumed is refused before any work.
"""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest

import solver
from flowstruct import open_history
from solver.cli import main

SPACING = 0.1
QUICK = {"spacing": SPACING, "output_interval": 0.02}

# Taylor-Green in a periodic box with tracers seeded at 0.04 s around the centre.
TRACERS = """
[tracers]
radius = 0.3
start = 0.04
core = [0.5, 0.5]
"""


def _assert_same_frames(full, resumed, spacing):
    a, b = open_history(full), open_history(resumed)
    assert a.sizes == b.sizes
    np.testing.assert_array_equal(a.time.values, b.time.values)
    for name in ("position", "velocity"):
        diff = np.abs(a[name].values - b[name].values)
        assert np.isnan(a[name].values).sum() == np.isnan(b[name].values).sum(), name
        assert np.nanmax(diff) <= 1e-9 * spacing, name
    np.testing.assert_array_equal(a.kind.values, b.kind.values)


def _resume_in_two(scene_of, tmp_path, split, end):
    """The run to ``end`` at once (full.nc), and to ``split`` then resumed to ``end``."""
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    solver.run(scene_of(end), full, progress=False)
    solver.run(scene_of(split), resumed, progress=False)
    summary = solver.run(scene_of(end), resumed, progress=False, resume=True)
    assert summary.status == "completed"
    return full, resumed


@pytest.mark.parametrize("layout", ["frames", "compact"])
def test_resumed_dam_break_equals_the_uninterrupted_run(tmp_path, layout):
    # Walls: their effective masses are state the resumed run takes from the last frame;
    # in the compact layout their positions come from frame 0.
    def scene_of(end):
        return solver.load_scene("dam_break_2d", end_time=end, output__layout=layout,
                                 **QUICK)

    full, resumed = _resume_in_two(scene_of, tmp_path, 0.06, 0.1)
    _assert_same_frames(full, resumed, SPACING)
    with netCDF4.Dataset(resumed) as nc:  # appended in its own layout
        assert nc["time"].ndim == (2 if layout == "frames" else 1)
    assert open_history(resumed).attrs["resume_step"] == open_history(full).attrs["resume_step"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.nc", "resumed.nc"]


@pytest.mark.parametrize("split", [None, 0.06], ids=["before-seeding", "after-seeding"])
def test_resumed_tracers_equal_the_uninterrupted_run(tmp_path, split):
    path = tmp_path / "tg.toml"
    base = solver.load_scene("taylor_green_2d", spacing=SPACING, output_interval=0.02)
    path.write_text(base.toml_text + TRACERS)
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    solver.run(solver.load_scene(path, end_time=0.08), full, progress=False)
    if split is None:
        # tracers.start must be before end_time: a step cap stops the run before seeding.
        first = solver.load_scene(path, end_time=0.08, numerics__max_steps=3)
    else:
        first = solver.load_scene(path, end_time=split)
    solver.run(first, resumed, progress=False)
    if split is None:
        assert not (open_history(resumed).kind.values == 2).any()  # not seeded yet
    solver.run(solver.load_scene(path, end_time=0.08), resumed, progress=False, resume=True)
    _assert_same_frames(full, resumed, SPACING)
    ds = open_history(resumed)
    assert (ds.kind.values == 2).sum() > 0 and "parent" in ds


def test_resume_through_the_command_line(tmp_path, capsys):
    out = tmp_path / "db.nc"
    common = ["run", "dam_break_2d", "--out", str(out), "--no-progress", "--set",
              f"spacing={SPACING}", "--set", "output_interval=0.02"]
    assert main([*common, "--set", "end_time=0.04"]) == 0
    assert main([*common, "--set", "end_time=0.06", "--resume"]) == 0
    assert open_history(out).sizes["time"] == 4
    capsys.readouterr()
    # Already at end_time, a changed scene, a missing file: one line each, nothing touched.
    before = out.read_bytes()
    for extra, message in [
        (["--set", "end_time=0.06"], "already reaches t = 0.06"),
        (["--set", "end_time=0.1", "--set", "fluid.c_s=40"], "(fluid)"),
        (["--set", "end_time=0.1", "--backend", "cuda"], "only the cpu backend"),
    ]:
        assert main([*common, *extra, "--resume"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --resume") and message in err[0], err
    assert out.read_bytes() == before
    code = main(["run", "dam_break_2d", "--out", str(tmp_path / "none.nc"), "--resume"])
    assert code == 2 and "does not exist" in capsys.readouterr().err


def test_a_scene_with_an_inlet_is_not_resumable(tmp_path):
    scene = solver.load_scene("test_case_1")
    out = tmp_path / "tc1.nc"
    out.write_bytes(b"not used")
    with pytest.raises(ValueError, match=r"\[inlet\] cannot be resumed"):
        solver.run(scene, out, resume=True, progress=False)


def test_the_delta_scheme_is_refused_with_a_message(tmp_path):
    out = tmp_path / "tg.nc"
    scene = solver.load_scene("taylor_green_2d", spacing=0.1, end_time=0.02,
                              output_interval=0.01, numerics__scheme="delta")
    solver.run(scene, out, progress=False)
    longer = solver.load_scene("taylor_green_2d", spacing=0.1, end_time=0.04,
                               output_interval=0.01, numerics__scheme="delta")
    with pytest.raises(ValueError, match="scheme = 'delta' cannot be resumed"):
        solver.run(longer, out, progress=False, resume=True)
