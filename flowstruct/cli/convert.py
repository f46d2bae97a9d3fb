"""``flowstruct convert INPUT... --out FILE.nc``: another code's output (or a history) as a
CF-1.11 particle history with the solver's layout (:mod:`flowstruct.io.convert`)."""

from __future__ import annotations

from .inputs import add_input_arguments


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct convert``."""
    parser.description = (
        "Write any particle output that flowstruct reads (PySPH, DualSPHysics, VTK XML "
        "series, a history) as a CF-1.11 particle history (data_schema.md), keeping the "
        "source's run parameters as attributes.")
    add_input_arguments(parser, "inputs", nargs="+", what="the output of one run")
    parser.add_argument("--out", required=True, metavar="FILE.nc",
                        help="the history to write (netCDF)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace --out if it exists (without it, it is refused)")
    parser.add_argument("--compression", choices=["zlib", "zstd", "none"], default="zlib",
                        help="the history's compression filter (default zlib, as the solver's)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress (by default: the frames written, on stderr)")


def command(args) -> int:
    """Open, write ``--out`` through a temporary file, print it. Errors:
    :func:`flowstruct.cli.main`."""
    from solver.core.output_guard import atomic_output

    from ..io.checks import refuse_overwrite
    from ..io.convert import write_history
    from ..io.history import open_history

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
