"""``flowstruct export-vtk HISTORY --out DIR``: compressed VTU point files and a ``.pvd``
time series for ParaView, with derived fields (:func:`flowstruct.export.vtk.export_vtk`); the
walls once; optionally an XDMF beside the history and one VTKHDF file."""

from __future__ import annotations

from pathlib import Path

from ..export.vtk import (DEFAULT_FIELDS, DERIVED_FIELDS, PLAIN_FIELDS, cli_fields, export_vtk,
                          output_names, static_mask, write_xdmf)
from .inputs import add_input_arguments
from .options import add_output_arguments, add_progress_argument, add_vgt_arguments


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct export-vtk``."""
    add_input_arguments(parser)  # any format, --format, --reader-option (.inputs)
    add_output_arguments(parser, "DIR", "output directory (gets <stem>_NNNN.vtu, "
                         "<stem>_walls.vtu and <stem>.pvd)", replaced="files")
    known = ",".join(PLAIN_FIELDS + DERIVED_FIELDS)
    parser.add_argument("--fields", default=None,
                        help=f"comma-separated point data added to the defaults "
                             f"({','.join(DEFAULT_FIELDS)}), from {known}")
    parser.add_argument("--only-fields", default=None, dest="only_fields",
                        help="comma-separated point data written instead of the defaults")
    add_vgt_arguments(parser)
    parser.add_argument("--walls-in-frames", action="store_true", dest="walls_in_frames",
                        help="write the static walls in every frame's file, with each "
                             "frame's density and pressure (default: once, <stem>_walls.vtu)")
    parser.add_argument("--xdmf", action="store_true",
                        help="also write HISTORY.xdmf beside the history, for ParaView to "
                             "open the netCDF file directly")
    parser.add_argument("--vtkhdf", action="store_true",
                        help="also write DIR/<stem>.vtkhdf, the same fields as one VTKHDF "
                             "time-series file (ParaView 5.12 or later)")
    add_progress_argument(parser)


def command(args) -> int:
    """Export; print the .pvd (and .xdmf, .vtkhdf) path. Errors: :func:`flowstruct.cli.main`.

    Every output (the .vtu files, the .pvd, the .xdmf, the .vtkhdf) is checked before any
    is written: none over the history, none over an existing file without ``--overwrite``."""
    from solver.core.output_guard import check_folder

    from ..io.checks import check_analysis, refuse_overwrite, safe_name
    from ..io import open_history

    fields = cli_fields(args.fields, args.only_fields)
    check_analysis([args.eps_A], 1, args.method)
    if Path(args.out).is_file():  # the history itself is named so, any other file below
        refuse_overwrite([args.out], [args.history])
    check_folder(args.out, "--out")
    stem = safe_name(Path(args.history).stem)
    outputs = [Path(args.out) / f"{stem}.pvd"]
    if args.xdmf:
        outputs.append(Path(args.history).with_suffix(".xdmf"))
    if args.vtkhdf:
        outputs.append(Path(args.out) / f"{stem}.vtkhdf")
    refuse_overwrite(outputs, [args.history], overwrite=args.overwrite)
    walls = "frames" if args.walls_in_frames else "once"
    ds = open_history(args.history, chunks={"time": 1})
    try:
        once = walls == "once" and bool(static_mask(ds).any())
        names = output_names(stem, ds.sizes["time"], walls=once)[:-1]  # and the .pvd
        refuse_overwrite(outputs + [Path(args.out) / name for name in names],
                         [args.history], overwrite=args.overwrite)
        pvd = export_vtk(ds, args.out, fields=fields, eps_A=args.eps_A, method=args.method,
                         stem=stem, progress=not args.no_progress, overwrite=args.overwrite,
                         walls=walls)
        if args.vtkhdf:
            from ..export.vtkhdf import write_vtkhdf

            vtkhdf = write_vtkhdf(ds, outputs[-1], fields=fields, eps_A=args.eps_A,
                                  method=args.method, progress=not args.no_progress,
                                  overwrite=args.overwrite)
    finally:
        ds.close()
    print(f"pvd                {pvd}")
    if args.xdmf:
        print(f"xdmf               {write_xdmf(args.history, overwrite=args.overwrite)}")
    if args.vtkhdf:
        print(f"vtkhdf             {vtkhdf}")
    return 0

