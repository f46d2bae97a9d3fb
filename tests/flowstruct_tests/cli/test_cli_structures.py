"""``flowstruct structures`` (flowstruct.cli.structures) through :func:`flowstruct.cli.main`
on a tiny 2D history: one Lamb-Oseen vortex moving along x over three frames. The file is
what :func:`flowstruct.write_structures` writes; the options are checked before any work;
nothing is written over the input or an existing output without ``--overwrite``."""

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from _structure_flows import lamb_oseen_circulation, vortex_frames

import flowstruct
from flowstruct.cli import main
from flowstruct.io.convert import write_history

CENTRES = [(-0.3, 0.0), (-0.2, 0.0), (-0.1, 0.0)]


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    ds = vortex_frames([[c] for c in CENTRES], n=30)
    return Path(write_history(ds, tmp_path_factory.mktemp("vortex") / "vortex.nc"))


@pytest.fixture(scope="module")
def written(history, tmp_path_factory):
    """The command's file, figure and printed lines, and write_structures' own file."""
    folder = tmp_path_factory.mktemp("structures")
    out = folder / "s.nc"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["structures", str(history), "--kind", "rotation", "--out", str(out),
                     "--no-progress"])
    direct = flowstruct.write_structures(history, folder / "direct.nc", figure=False,
                                         progress=False)
    return code, out, printed.getvalue(), direct["structures"]


def test_structures_command_writes_what_write_structures_writes(written, tmp_path):
    code, out, printed, expected = written
    assert code == 0
    assert str(out) in printed and out.with_suffix(".png").exists()
    with xr.open_dataset(out) as got, xr.open_dataset(expected) as want:
        np.testing.assert_array_equal(got.structure_label.values, want.structure_label.values)
        np.testing.assert_array_equal(got.track.values, want.track.values)
        np.testing.assert_array_equal(got.circulation.values, want.circulation.values)
        assert int(got.structure_label.max()) >= 0


def test_printed_lines_name_each_output(written):
    _, out, printed, _ = written
    lines = printed.splitlines()
    assert lines[0].startswith("input ") and "3 frames, 900 particles" in lines[0]
    assert lines[1:] == [f"{'structures':18s} {out}",
                         f"{'figure':18s} {out.with_suffix('.png')}"]


def test_the_vortex_is_one_structure_on_one_track_at_its_centre(written, history):
    """One structure per frame whose centroid is within h of the vortex centre, one track
    through the three frames, no events; its circulation below the exact one inside the
    disk of its area, 1 - exp(-r^2/rc^2), by at most 15% (a 42-particle disk on a 30 x 30
    jittered lattice: measured 7-11% low; the 2% check at 80 x 80 is test_tracks')."""
    _, out, _, _ = written
    h = flowstruct.open_history(history).attrs["smoothing_length"]
    with xr.open_dataset(out) as s:
        assert s.sizes["structure"] == 1 and s.sizes["event"] == 0
        assert s.attrs["kind"] == "rotation_dominated"
        dist = np.linalg.norm(s.centroid.values[:, 0] - np.array(CENTRES), axis=1)
        assert dist.max() < h
        np.testing.assert_array_equal(s.track.values, [[0], [0], [0]])
        np.testing.assert_array_equal([s.track_start.values, s.track_end.values],
                                      [[0.0], [2.0]])
        radius = np.sqrt(s.volume.values[:, 0] / np.pi)
        ratio = s.circulation.values[:, 0] / lamb_oseen_circulation(radius, 1.0, 0.2)
        assert ((ratio > 0.85) & (ratio <= 1.0)).all(), ratio


@pytest.mark.parametrize("args,message", [
    (["--threshold", "0"], "--threshold must be in (0, 1]"),
    (["--threshold", "1.5"], "--threshold must be in (0, 1]"),
    (["--min-particles", "0"], "--min-particles must be at least 1"),
    (["--min-particles", "2000000000"], "the bound of --min-particles"),
    (["--eps-A", "-1"], "eps_A must be finite and >= 0"),
    (["--kind", "sideways"], "sideways"),
])
def test_structures_command_refuses_bad_options(history, tmp_path, capsys, args, message):
    out = tmp_path / "s.nc"
    assert main(["structures", str(history), "--out", str(out), "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists() and not out.with_suffix(".png").exists()


def test_structures_command_never_writes_over_its_input(history, capsys):
    before = history.read_bytes()
    assert main(["structures", str(history), "--out", str(history)]) == 2
    assert "refusing to write over an input" in capsys.readouterr().err
    assert history.read_bytes() == before


def test_no_figure_min_particles_and_overwrite(history, tmp_path, capsys):
    """--no-figure writes no PNG and prints no figure line; --min-particles above the
    vortex's size leaves no structure; an existing --out is refused, then replaced with
    --overwrite."""
    out = tmp_path / "s.nc"
    args = ["structures", str(history), "--out", str(out), "--no-progress", "--no-figure",
            "--min-particles", "1000"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[1:] == [f"{'structures':18s} {out}"]
    assert not out.with_suffix(".png").exists()
    with xr.open_dataset(out) as s:
        assert s.sizes["structure"] == 0 and int(s.structure_label.max()) == -1
        assert int(s.attrs["min_particles"]) == 1000
    stamp = out.stat().st_mtime_ns
    assert main(args) == 2
    assert "exists: pass --overwrite" in capsys.readouterr().err
    assert out.stat().st_mtime_ns == stamp
    assert main(args[:-2] + ["--overwrite"]) == 0
    with xr.open_dataset(out) as s:
        assert s.sizes["structure"] == 1
