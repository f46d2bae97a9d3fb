"""``flowstruct export-vtk`` (flowstruct.cli.export_vtk) through :func:`flowstruct.cli.main`
on a tiny 2D compact history: 36 fluid particles in solid rotation and a static wall of
10, three frames. The files it names and prints, the fields it is given, the walls once
or in every frame, the XDMF and VTKHDF beside, and every refusal before any file is
written (the writer itself: tests/flowstruct_tests/export/test_vtk*.py)."""

import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from flowstruct.cli import main
from flowstruct.export.vtk import DEFAULT_FIELDS, output_names
from solver.core import schema
from solver.core.history import HistoryWriter

W = 2.0      # the fluid's angular velocity: vorticity 2 W
DX = 0.1
TIMES = (0.0, 0.1, 0.2)
#: The default point data of a 2D history: no R (the 2D invariants are P, Q, Delta).
FIELDS_2D = set(DEFAULT_FIELDS) - {"R"}


def _write(path):
    g = (np.arange(6) + 0.5) * DX
    fluid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    # The wall far below (beyond the kernel's support, 2 h): the fluid's VGT is the
    # rotation's own, exactly.
    wall = np.column_stack([np.arange(10) * DX, np.full(10, -1.0)])
    x = np.vstack([fluid, wall])
    kind = np.r_[np.zeros(36), np.ones(10)].astype(np.int8)
    attrs = {"scene": "synthetic", "kernel": "wendland_c2", "dimension": 2, "spacing": DX,
             "smoothing_length": 1.3 * DX, "neighbours": 20.0, "rho0": 1000.0, "c_s": 20.0,
             "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0,
             "background_pressure": 0.0, "clamp_negative_pressure": False,
             "periodic": (False, False), "domain_lower": (-2.0, -2.0),
             "domain_upper": (2.0, 2.0), "precision": "float64", "code_version": "test",
             "scene_toml": ""}
    centre = fluid.mean(axis=0)
    with HistoryWriter(path, particle_id=np.arange(46), mass=np.full(46, 1000 * DX ** 2),
                       kind=kind, dimension=2, attrs=attrs, layout=schema.LAYOUT_COMPACT,
                       static_kinds=schema.STATIC_KINDS) as writer:
        for t in TIMES:
            v = np.zeros_like(x)
            v[:36] = W * np.column_stack([-(fluid[:, 1] - centre[1]), fluid[:, 0] - centre[0]])
            writer.write_frame(t, x, v, np.full(46, 1000.0), np.full(46, 10.0 * (1 + t)))
    return path


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("hist") / "spin.nc")


def _pvd(path):
    """(timestep, file) of each DataSet of a .pvd."""
    return [(float(d.get("timestep")), d.get("file"))
            for d in ET.parse(path).getroot().iter("DataSet")]


def test_writes_the_frames_the_walls_once_and_the_pvd_and_prints_it(history, tmp_path,
                                                                    capsys):
    out = tmp_path / "vtk"
    assert main(["export-vtk", str(history), "--out", str(out), "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("input ") and "46 particles (36 fluid)" in lines[0]
    assert lines[-1] == f"{'pvd':18s} {out / 'spin.pvd'}"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        output_names("spin", 3, walls=True))
    frames = [t for t, _ in _pvd(out / "spin.pvd")]
    np.testing.assert_allclose(sorted(set(frames)), TIMES)
    mesh = meshio.read(out / "spin_0001.vtu")
    assert len(mesh.points) == 36 and set(mesh.point_data) == FIELDS_2D
    # The known answer: the solid rotation's vorticity, 2 W, at every fluid particle.
    np.testing.assert_allclose(np.squeeze(mesh.point_data["vorticity"]), 2 * W, rtol=1e-10)
    walls = meshio.read(out / "spin_walls.vtu")
    assert len(walls.points) == 10
    np.testing.assert_array_equal(np.squeeze(walls.point_data["kind"]), 1)


def test_walls_in_frames_and_the_field_options(history, tmp_path, capsys):
    out = tmp_path / "a"
    assert main(["export-vtk", str(history), "--out", str(out), "--no-progress",
                 "--walls-in-frames", "--only-fields", "pressure"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(output_names("spin", 3))
    mesh = meshio.read(out / "spin_0002.vtu")
    assert len(mesh.points) == 46 and set(mesh.point_data) == {"pressure"}
    np.testing.assert_allclose(np.squeeze(mesh.point_data["pressure"]), 12.0)  # frame 2's
    out = tmp_path / "b"
    assert main(["export-vtk", str(history), "--out", str(out), "--no-progress",
                 "--fields", "mass,vgt_valid"]) == 0
    names = set(meshio.read(out / "spin_0000.vtu").point_data)
    assert names == FIELDS_2D | {"mass", "vgt_valid"}
    capsys.readouterr()


def test_xdmf_beside_the_history_and_vtkhdf_in_the_folder(tmp_path, capsys):
    history = _write(tmp_path / "spin.nc")
    out = tmp_path / "vtk"
    assert main(["export-vtk", str(history), "--out", str(out), "--no-progress", "--xdmf",
                 "--vtkhdf", "--only-fields", "density"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-3:] == [f"{'pvd':18s} {out / 'spin.pvd'}",
                          f"{'xdmf':18s} {tmp_path / 'spin.xdmf'}",
                          f"{'vtkhdf':18s} {out / 'spin.vtkhdf'}"]
    assert (tmp_path / "spin.xdmf").stat().st_size > 0
    assert (out / "spin.vtkhdf").stat().st_size > 0


@pytest.mark.parametrize(("options", "message"), [
    (["--fields", "nope"], "unknown field(s) ['nope']"),
    (["--fields", "Q", "--only-fields", "Q"], "not both"),
    (["--only-fields", " , "], "--only-fields names no field"),
    (["--eps-A", "-1"], "eps_A must be finite and >= 0"),
])
def test_bad_options_are_refused_before_any_file(history, tmp_path, capsys, options,
                                                 message):
    out = tmp_path / "vtk"
    assert main(["export-vtk", str(history), "--out", str(out), *options]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_existing_outputs_the_history_and_a_file_as_out_are_refused(history, tmp_path,
                                                                    capsys):
    out = tmp_path / "vtk"
    args = ["export-vtk", str(history), "--out", str(out), "--no-progress",
            "--only-fields", "density"]
    assert main(args) == 0
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert main(args) == 2  # without --overwrite: the .pvd exists
    assert "spin.pvd exists: pass --overwrite" in capsys.readouterr().err
    (out / "spin.pvd").unlink()  # a frame file left alone is refused too, before writing
    assert main(args) == 2
    assert "spin_0000.vtu exists" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == {
        k: v for k, v in stamps.items() if k != "spin.pvd"}
    assert main(args + ["--overwrite"]) == 0
    # --out naming the history, or any other file: refused, the file untouched.
    before = history.read_bytes()
    assert main(["export-vtk", str(history), "--out", str(history)]) == 2
    assert "refusing to write over an input" in capsys.readouterr().err
    assert history.read_bytes() == before
    other = tmp_path / "notes.txt"
    other.write_text("keep")
    assert main(["export-vtk", str(history), "--out", str(other)]) == 2
    assert "is a file: expected a folder" in capsys.readouterr().err
    assert other.read_text() == "keep"


def test_the_stem_is_the_history_name_made_safe(tmp_path, capsys):
    history = _write(tmp_path / "my run.nc")
    out = tmp_path / "vtk"
    assert main(["export-vtk", str(history), "--out", str(out), "--no-progress",
                 "--only-fields", "density"]) == 0
    assert (out / "my_run.pvd").exists() and (out / "my_run_0000.vtu").exists()
    assert Path(capsys.readouterr().out.splitlines()[-1].split()[-1]) == out / "my_run.pvd"
