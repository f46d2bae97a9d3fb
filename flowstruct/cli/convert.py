"""``flowstruct convert INPUT... --out FILE.nc``: another code's output (or a history) as a
CF-1.11 particle history with the solver's layout (:mod:`flowstruct.io.convert`)."""

from __future__ import annotations

from .inputs import add_input_arguments
from .options import add_output_arguments, add_progress_argument


#: The command's description in its ``--help``.
DESCRIPTION = (
    "Write any particle output that flowstruct reads (PySPH, DualSPHysics, VTK XML "
    "series, a history) as a CF-1.11 particle history (data_schema.md), keeping the "
    "source's run parameters as attributes.")


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct convert``."""
    add_input_arguments(parser, "inputs", nargs="+", what="the output of one run")
    add_output_arguments(parser, "FILE.nc", "the history to write (netCDF)", replaced="--out")
    parser.add_argument("--compression", choices=["zlib", "zstd", "none"], default="zlib",
                        help="the history's compression filter (default zlib, as the solver's)")
    add_progress_argument(parser, "no progress (by default: the frames written, on stderr)")


def command(args) -> int:
    """Open, write ``--out`` through a temporary file, print it. Errors:
    :func:`flowstruct.cli.main`."""
    from solver.core.output_guard import atomic_output

    from ..io.checks import refuse_overwrite
    from ..io.convert import write_history
    from ..io import open_history

    spec = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    refuse_overwrite([args.out], _existing(args.inputs), overwrite=args.overwrite)
    ds = open_history(spec, chunks={"time": 1})
    try:
        compression = None if args.compression == "none" else args.compression
        with atomic_output(args.out, overwrite=args.overwrite) as temporary:
            write_history(ds, temporary, compression=compression,
                          progress=not args.no_progress)
    finally:
        ds.close()
    print(f"{'history':18s} {args.out}")
    return 0


def _existing(inputs):
    """The inputs that are paths (a glob is not one: its files are found later)."""
    import glob

    found = []
    for item in inputs:
        found.extend(glob.glob(item) if any(c in item for c in "*?[") else [item])
    return found
