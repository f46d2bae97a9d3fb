"""Format detection (flowstruct.io.readers.detect) and open_history on every format.

The format is told from the bytes, so each fixture is also copied under a wrong name;
open_history must then give what the format's own reader gives (open_pysph,
open_dualsphysics are what it calls), and a file of no known format one line naming
every format tried.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

import flowstruct
from flowstruct import HistoryFormatError, open_history
from flowstruct.cli.inputs import parse_reader_options
from flowstruct.io.readers import detect as det
from flowstruct.io.readers import open_dualsphysics, open_pysph

DATA = Path(__file__).resolve().parents[3] / "data"
DSPH_3D = {"kernel": "wendland_c2", "spacing": 0.1, "coefh": 0.7, "time_out": 0.05}


def _same(a, b):
    for name in ("time", "particle", "position", "velocity", "density", "pressure", "mass",
                 "kind"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


@pytest.mark.parametrize(("path", "expected"), [
    ("legacy_dam_break_2d.nc", "history"),
    ("pysph_dam_break_2d/dam_break_2d_00000.hdf5", "pysph"),
    ("pysph_dam_break_2d_npz/dam_break_2d_00000.npz", "pysph"),
    ("dualsphysics_3d/PartFluid_0000.vtk", "dualsphysics"),
    ("dualsphysics_2d/PartAll_0000.csv", "dualsphysics"),
    ("dualsphysics_bi4/data/Part_0000.bi4", "dualsphysics"),
    ("README.md", None),
])
def test_sniff_tells_each_fixture_by_its_bytes(path, expected, tmp_path):
    renamed = tmp_path / "renamed.dat"  # no name to go by
    shutil.copy(DATA / path, renamed)
    assert det.sniff(str(DATA / path))[0] == expected
    assert det.sniff(str(renamed))[0] == expected


def test_a_pysph_file_named_like_a_history_opens_as_pysph(tmp_path):
    # The case: a PySPH file given where a history is expected. Renamed .nc, it
    # is still PySPH's (its groups), and reads as open_pysph reads it.
    folder = tmp_path / "run"
    shutil.copytree(DATA / "pysph_dam_break_3d", folder)
    (folder / "notes.dat").write_text("a stray file of no format: left aside in a folder")
    ds = open_history(folder)
    _same(ds, open_pysph(str(DATA / "pysph_dam_break_3d" / "*.hdf5")))
    assert ds.attrs["input_format"] == "pysph"
    one = open_history(folder / "dam_break_3d_00000.hdf5")  # one file: its run
    assert one.sizes["time"] == 3


def test_unknown_file_is_one_line_naming_every_format(tmp_path):
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01 not particles at all")
    with pytest.raises(HistoryFormatError) as info:
        open_history(junk)
    message = str(info.value)
    assert "\n" not in message and str(junk) in message
    for name in det.FORMATS.values():
        assert name in message
    assert "featureType" in message and "'particles'" in message and "<VTKFile" in message


def test_folders_and_globs_of_dualsphysics_output():
    direct = open_dualsphysics([DATA / "dualsphysics_3d" / "PartFluid_*.vtk",
                                DATA / "dualsphysics_3d" / "PartBound_*.vtk"], **DSPH_3D)
    _same(open_history(DATA / "dualsphysics_3d", **DSPH_3D), direct)
    _same(open_history(str(DATA / "dualsphysics_3d" / "Part*.vtk"), **DSPH_3D), direct)


def test_reader_options_unknown_to_the_reader_are_refused():
    with pytest.raises(ValueError, match=r"not options of open_pysph"):
        open_history(DATA / "pysph_dam_break_3d", spacng=0.1)
    with pytest.raises(ValueError, match=r"history takes no reader options"):
        open_history(DATA / "legacy_dam_break_2d.nc", kernel="wendland_c2")


def test_format_forces_the_reader(tmp_path):
    # Forced to the VTK XML reader, a PySPH file is refused by that reader, by name.
    with pytest.raises(HistoryFormatError, match="not a readable VTK XML file"):
        open_history(DATA / "pysph_dam_break_3d" / "dam_break_3d_00000.hdf5",
                     format="vtk_xml", kernel="wendland_c2")


def test_mixed_folder_is_refused_naming_both(tmp_path):
    shutil.copy(DATA / "legacy_dam_break_2d.nc", tmp_path)
    shutil.copy(DATA / "pysph_dam_break_2d" / "dam_break_2d_00000.hdf5", tmp_path)
    with pytest.raises(HistoryFormatError, match="several formats"):
        open_history(tmp_path)


def test_describe_line():
    line = det.describe(open_history(DATA / "dualsphysics_bi4", kernel="wendland_c2"))
    # The example line, from the real DualSPHysics 5.2 parts.
    assert line == ("DualSPHysics 5.2 run, 2 frames, 15,844 particles (5,700 fluid), "
                    "dp 0.05 m, h 0.104 m, 3D")
    assert det.describe(open_history(DATA / "legacy_dam_break_2d.nc")).startswith(
        "flowstruct solver history, 3 frames, 168 particles (50 fluid)")


def test_parse_reader_options():
    assert parse_reader_options(["kernel=wendland_c2", "spacing=0.05", "fields.velocity=Vel",
                                 "allow_partial=true", "kinds.3=fluid"]) == {
        "kernel": "wendland_c2", "spacing": 0.05, "fields": {"velocity": "Vel"},
        "allow_partial": True, "kinds": {3: "fluid"}}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_reader_options(["kernel"])


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _cli(capsys, *args):
    """``flowstruct ARGS`` in this process (flowstruct.cli.main: what the program runs)."""
    from flowstruct.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return _Result(code, out.out, out.err)


def test_cli_analyse_takes_a_pysph_folder_and_a_dualsphysics_run(tmp_path, capsys):
    # The demonstrations: no argument beyond the paths. The DualSPHysics run is
    # the real .bi4 parts in a run folder whose Run.out names the kernel, as DualSPHysics
    # writes it (Kernel="Wendland").
    run = tmp_path / "Hydrostatic_out"
    shutil.copytree(DATA / "dualsphysics_bi4" / "data", run / "data")
    (run / "Run.out").write_text('Kernel="Wendland"\n')
    for source, line in ((DATA / "pysph_dam_break_3d", "PySPH run, 3 frames, 3,291 particles"),
                         (run, "DualSPHysics 5.2 run, 2 frames, 15,844 particles")):
        out = _cli(capsys, "analyse", source, "--out-dir", tmp_path / source.name, "--no-figures")
        assert out.returncode == 0, out.stderr
        first = out.stdout.splitlines()[0]
        assert first.startswith("input ") and line in first
        assert (tmp_path / source.name / f"{source.name}_qr_pdf.nc").exists()
    converted = _cli(capsys, "convert", run, "--out", tmp_path / "h.nc")
    assert converted.returncode == 0, converted.stderr
    assert flowstruct.open_history(tmp_path / "h.nc").sizes["particle"] == 15844


def test_cli_unknown_input_and_missing_option_are_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.hdf5"
    junk.write_text("nothing")
    out = _cli(capsys, "analyse", junk, "--out-dir", tmp_path)
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "no known particle-output format" in out.stderr
    out = _cli(capsys, "export-vtk", DATA / "dualsphysics_bi4", "--out", tmp_path / "v")
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "kernel" in out.stderr and "--reader-option KEY=VALUE" in out.stderr


def test_cli_xdmf_needs_a_history(tmp_path, capsys):
    out = _cli(capsys, "export-vtk", DATA / "pysph_dam_break_3d", "--out", tmp_path / "v",
               "--xdmf")
    assert out.returncode == 2 and "run flowstruct convert first" in out.stderr
    assert not (tmp_path / "v").exists()
