"""The input of every analysis command: any format, ``--format``, ``--reader-option``.

Each command that reads histories takes a file, a folder or a glob of any format that
:mod:`flowstruct.io.readers.detect` recognises (our histories, PySPH, DualSPHysics, VTK XML),
and prints one line saying what it found ("input  PySPH run, 3 frames, ..."). Keywords
that the files lack (a VTK series' kernel, PartVTK's spacing, ...) are given as
``--reader-option KEY=VALUE`` (repeated; ``KEY.SUB=VALUE`` builds a mapping, e.g.
``fields.velocity=Vel``), and reach :func:`flowstruct.open_history` through
:func:`flowstruct.io.readers.detect.reader_options` while the command runs.

``flowstruct pdf`` reads its histories frame by frame with netCDF alone (on dask workers
too), so other codes' output is first converted (:func:`flowstruct.io.convert.write_history`)
into a temporary folder beside ``--out``, removed when the command ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import sys
from pathlib import Path

from ..io.readers.detect import FORMATS

#: The column width of the lines the commands print (``name  path``).
_LABEL = 18


def add_input_arguments(parser, name="history", nargs=None, what="a particle history"):
    """The positional input(s) ``name``, ``--format`` and ``--reader-option``."""
    parser.add_argument(name, nargs=nargs, metavar=name.upper().rstrip("S") if nargs else None,
                        help=f"{what}: our netCDF history, or another code's output (PySPH "
                             ".hdf5/.npz, DualSPHysics .bi4/.vtk/.csv, VTK XML .vtu/.vtp/.pvd)"
                             ": a file, a folder or a quoted glob; the format is detected "
                             "from the contents")
    parser.add_argument("--format", choices=sorted(FORMATS),
                        help="read the input as this format instead of detecting it")
    parser.add_argument("--reader-option", action="append", default=[], metavar="KEY=VALUE",
                        dest="reader_options",
                        help="a keyword of the format's reader where the files lack it, e.g. "
                             "kernel=wendland_c2, smoothing_length=0.013, spacing=0.01, "
                             "time_out=0.05, coefh=1.2, rho0=1000, fields.velocity=Vel "
                             "(repeat for several)")


def _value(text):
    """A command-line value: JSON (numbers, true/false, lists) where it parses, else text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_reader_options(items):
    """``["KEY=VALUE", "A.B=VALUE", ...]`` -> ``{"KEY": VALUE, "A": {"B": VALUE}}``."""
    options = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--reader-option {item!r}: expected KEY=VALUE, e.g. "
                             "kernel=wendland_c2")
        head, dot, sub = key.partition(".")
        if dot:
            options.setdefault(head, {})[_value(sub) if sub.isdigit() else sub] = _value(text)
        else:
            options[key] = _value(text)
    return options


def announce(line):
    """Print the detection line of an input (stdout, beside the outputs' lines)."""
    print(f"{'input':{_LABEL}s} {line}", flush=True)


@contextlib.contextmanager
def reading(args):
    """While a command runs: its ``--format`` / ``--reader-option`` for every
    :func:`flowstruct.open_history` it calls, which prints each input's detection line;
    ``pdf``'s inputs of other formats converted first (module docstring)."""
    from ..io.readers.detect import reader_options

    if not hasattr(args, "reader_options"):  # a command that reads no history (sweep)
        yield
        return
    options = parse_reader_options(args.reader_options)
    with reader_options(format=args.format, announce=announce, **options):
        try:
            if getattr(args, "xdmf", False):
                _refuse_xdmf_of_other_formats(args)
            with _converted(args, options) if hasattr(args, "files") else _nothing():
                yield
        except ValueError as err:
            hinted = _with_option_hint(err)
            if hinted is err:
                raise
            raise hinted from err


@contextlib.contextmanager
def _nothing():
    yield


def _with_option_hint(err):
    """A reader's "pass kernel=..." / "give spacing=..." with the command line's way to
    give it; other errors as they are."""
    from ..io import HistoryFormatError

    text = str(err)
    if not (type(err) is ValueError or isinstance(err, HistoryFormatError)) \
            or not re.search(r"\b(pass|give)\b[^;]*\w=|\ballow_\w+=True", text):
        return err
    return type(err)(f"{text} (on the command line: --reader-option KEY=VALUE)")


def _refuse_xdmf_of_other_formats(args):
    from ..io.readers.detect import detect

    found = detect(args.history, args.format)
    if found.format != "history":
        raise ValueError(f"--xdmf: {args.history} is {FORMATS[found.format]}; XDMF "
                         "describes a netCDF history for ParaView: run flowstruct convert "
                         "first, then export-vtk --xdmf on the history")


@contextlib.contextmanager
def _converted(args, options):
    """``args.files`` with every input that is not a netCDF history replaced by its
    conversion, in a temporary folder beside ``--out`` (removed afterwards)."""
    from ..io.checks import safe_name
    from ..io.convert import write_history
    from ..io import open_history
    from ..io.readers.detect import detect

    folder = Path(args.out).resolve().parent / f".flowstruct-inputs-{os.getpid()}"
    files = []
    try:
        for spec in args.files:
            found = detect(spec, args.format)
            if found.format == "history":
                files.append(spec)
                continue
            ds = open_history(spec, chunks={"time": 1}, format=args.format, **options)
            try:
                folder.mkdir(parents=True, exist_ok=True)
                name = safe_name(Path(spec.rstrip("/*")).stem or Path(spec).parent.name,
                                 default="input")
                files.append(write_history(ds, folder / f"{name}.nc"))
            finally:
                ds.close()
            print(f"{'converted':{_LABEL}s} {spec} -> {files[-1]} (for the reduction)",
                  file=sys.stderr)
        args.files = files
        yield
    finally:
        shutil.rmtree(folder, ignore_errors=True)
