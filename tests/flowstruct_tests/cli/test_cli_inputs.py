"""The input of every analysis command (flowstruct.cli.inputs): the positional file(s),
``--format`` and ``--reader-option``; the reader options in force while a command runs;
the command line's hint on a reader's missing keyword; other formats converted for
``pdf`` in a temporary folder that goes away; a missing file or an empty glob named."""

import argparse
from pathlib import Path

import pytest

from flowstruct.cli import main
from flowstruct.cli.inputs import (
    _value,
    _with_option_hint,
    add_input_arguments,
    announce,
    parse_reader_options,
    reading,
)
from flowstruct.io import HistoryFormatError
from flowstruct.io.readers.detect import FORMATS, current_options

DATA = Path(__file__).resolve().parents[2] / "data"
HISTORY = DATA / "legacy_dam_break_2d.nc"
PYSPH_NPZ = DATA / "pysph_dam_break_2d_npz"


def _parser(**kwargs):
    parser = argparse.ArgumentParser(prog="t")
    add_input_arguments(parser, **kwargs)
    return parser


def test_arguments_take_one_or_several_inputs_a_format_and_repeated_options():
    args = _parser().parse_args(["h.nc", "--format", "pysph", "--reader-option", "a=1",
                                 "--reader-option", "b.c=x"])
    assert (args.history, args.format, args.reader_options) == ("h.nc", "pysph",
                                                                ["a=1", "b.c=x"])
    args = _parser(name="files", nargs="+").parse_args(["a.nc", "b*.nc"])
    assert args.files == ["a.nc", "b*.nc"] and args.format is None
    assert args.reader_options == []
    usage = _parser(name="files", nargs="+").format_usage()
    assert "FILE [FILE ...]" in usage  # "files" named in the singular
    with pytest.raises(SystemExit):  # only the readers' formats
        _parser().parse_args(["h.nc", "--format", "hdf4"])
    assert set(FORMATS) >= {"history", "pysph"}


@pytest.mark.parametrize(("text", "value"), [
    ("0.013", 0.013), ("1e-3", 1e-3), ("7", 7), ("true", True), ("[1, 2]", [1, 2]),
    ("wendland_c2", "wendland_c2"), ("", ""), ("Vel", "Vel"),
])
def test_values_are_json_where_they_parse_else_text(text, value):
    assert _value(text) == value and type(_value(text)) is type(value)


def test_options_split_at_the_first_equals_and_nest_on_a_dot():
    assert parse_reader_options([" kernel =wendland_c2", "name=a=b", "fields.velocity=Vel",
                                 "fields.pressure=Press", "kinds.3=fluid"]) == {
        "kernel": "wendland_c2", "name": "a=b",
        "fields": {"velocity": "Vel", "pressure": "Press"}, "kinds": {3: "fluid"}}
    assert parse_reader_options(None) == {} and parse_reader_options([]) == {}
    for bad in ("=0.1", "spacing"):
        with pytest.raises(ValueError, match=f"--reader-option '{bad}': expected KEY=VALUE"):
            parse_reader_options([bad])


def test_announce_prints_the_input_line_in_the_output_column(capsys):
    announce("PySPH run, 3 frames")
    assert capsys.readouterr().out == f"{'input':18s} PySPH run, 3 frames\n"


def test_reading_puts_the_format_and_options_in_force_for_the_command():
    args = argparse.Namespace(history="h.nc", format="pysph",
                              reader_options=["spacing=0.05", "fields.velocity=Vel"])
    assert current_options() == {"format": None, "options": {}}
    with reading(args):
        assert current_options() == {"format": "pysph", "options": {
            "spacing": 0.05, "fields": {"velocity": "Vel"}}}
    assert current_options() == {"format": None, "options": {}}
    with reading(argparse.Namespace()):  # a command that reads no history
        assert current_options() == {"format": None, "options": {}}


def test_a_readers_missing_keyword_gets_the_command_lines_way_to_give_it():
    err = ValueError("run.vtk: no kernel recorded; pass kernel=wendland_c2")
    hinted = _with_option_hint(err)
    assert type(hinted) is ValueError
    assert str(hinted).endswith("(on the command line: --reader-option KEY=VALUE)")
    fmt = _with_option_hint(HistoryFormatError("give spacing=0.01"))
    assert isinstance(fmt, HistoryFormatError) and "--reader-option" in str(fmt)
    for other in (ValueError("spacing must be > 0"), FileNotFoundError("pass kernel=x"),
                  KeyError("pass kernel=x")):
        assert _with_option_hint(other) is other  # not a reader's keyword: as it is
    args = argparse.Namespace(history="h.nc", format=None, reader_options=[])
    with pytest.raises(ValueError, match=r"--reader-option KEY=VALUE\)$") as info:
        with reading(args):
            raise ValueError("pass smoothing_length=0.1")
    assert str(info.value.__cause__) == "pass smoothing_length=0.1"


def test_xdmf_of_another_codes_output_is_refused_naming_its_format():
    args = argparse.Namespace(history=str(PYSPH_NPZ), format=None, reader_options=[],
                              xdmf=True)
    with pytest.raises(ValueError, match=r"--xdmf: .* is PySPH.*run flowstruct convert"):
        with reading(args):
            pass
    args.history = str(HISTORY)
    with reading(args):  # a netCDF history: no objection
        pass


def test_pdf_inputs_of_other_formats_are_converted_beside_out_and_removed(tmp_path, capsys):
    """``files``: a history stays as given; a PySPH run (a glob of its .npz) becomes a
    history in ``.flowstruct-inputs-<pid>`` beside ``--out``, gone after the block."""
    args = argparse.Namespace(files=[str(HISTORY), str(PYSPH_NPZ / "*.npz")], format=None,
                              reader_options=[], out=str(tmp_path / "pdf.nc"))
    with reading(args):
        kept, converted = (Path(f) for f in args.files)
        assert kept == HISTORY
        assert converted.parent.parent == tmp_path
        assert converted.parent.name.startswith(".flowstruct-inputs-")
        assert converted.suffix == ".nc" and converted.stat().st_size > 0
    assert not converted.parent.exists()
    captured = capsys.readouterr()
    assert f"{'converted':18s} {PYSPH_NPZ / '*.npz'} -> {converted}" in captured.err
    assert captured.out.startswith("input ")  # the PySPH run's detection line


@pytest.mark.parametrize(("command", "extra"), [
    ("structures", ["--out", "s.nc"]),
    ("export-vtk", ["--out", "v"]),
    ("pdf", ["--out", "p.nc"]),
])
def test_a_missing_file_or_an_empty_glob_is_named_in_one_line(tmp_path, capsys, command,
                                                              extra):
    extra = [str(tmp_path / e) if not e.startswith("-") else e for e in extra]
    missing = tmp_path / "missing.nc"
    assert main([command, str(missing), *extra]) == 2
    err = capsys.readouterr().err
    # One wording whether the command detects its inputs itself (pdf) or opens the history.
    assert err == f"error: {missing}: no such particle-output file\n"
    pattern = str(tmp_path / "none_*.nc")
    assert main([command, pattern, *extra]) == 2
    assert capsys.readouterr().err == f"error: {pattern}: no file matches this pattern\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written
