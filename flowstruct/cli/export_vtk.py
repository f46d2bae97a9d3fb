"""``flowstruct export-vtk HISTORY --out DIR``: VTU point files and a ``.pvd`` time series
for ParaView, with derived fields (:func:`flowstruct.vtk.export_vtk`)."""

from __future__ import annotations

from pathlib import Path

from ..vtk import DEFAULT_FIELDS, DERIVED_FIELDS, PLAIN_FIELDS, export_vtk, parse_fields, write_xdmf
from .inputs import add_input_arguments


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct export-vtk``."""
    add_input_arguments(parser)  # any format, --format, --reader-option (.inputs)
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (gets <stem>_NNNN.vtu and <stem>.pvd)")
    parser.add_argument("--fields", default=",".join(DEFAULT_FIELDS),
                        help="comma-separated point data, from "
                             f"{','.join(PLAIN_FIELDS + DERIVED_FIELDS)} "
                             f"(default: {','.join(DEFAULT_FIELDS)})")
    parser.add_argument("--eps-A", type=float, default=0.5, dest="eps_A",
                        help="VGT smoothing coefficient of eq. 28 (default 0.5)")
    parser.add_argument("--method", choices=["corrected", "sph"], default="corrected",
                        help="VGT estimate (default: corrected)")
    parser.add_argument("--xdmf", action="store_true",
                        help="also write HISTORY.xdmf beside the history, for ParaView to "
                             "open the netCDF file directly")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace files that exist (without it they are refused before "
                             "any is written)")


def command(args) -> int:
    """Export; print the .pvd (and .xdmf) path. Errors: :func:`flowstruct.cli.main`.

    Every output (the .vtu files, the .pvd, the .xdmf) is checked before any is written:
    none over the history, none over an existing file without ``--overwrite``."""
    from solver.core.output_guard import check_folder

    from ..checks import check_analysis, refuse_overwrite, safe_name
    from ..io import open_history

    fields = parse_fields(args.fields)
    check_analysis([args.eps_A], 1, args.method)
    if Path(args.out).is_file():  # the history itself is named so, any other file below
        refuse_overwrite([args.out], [args.history])
    check_folder(args.out, "--out")
    stem = safe_name(Path(args.history).stem)
    outputs = [Path(args.out) / f"{stem}.pvd"]
    if args.xdmf:
        outputs.append(Path(args.history).with_suffix(".xdmf"))
    refuse_overwrite(outputs, [args.history], overwrite=args.overwrite)
    ds = open_history(args.history, chunks={"time": 1})
    try:
        refuse_overwrite(outputs + _vtu_paths(args.out, stem, ds.sizes["time"]),
                         [args.history], overwrite=args.overwrite)
        pvd = export_vtk(ds, args.out, fields=fields, eps_A=args.eps_A, method=args.method,
                         stem=stem, progress=not args.no_progress, overwrite=args.overwrite)
    finally:
        ds.close()
    print(f"pvd                {pvd}")
    if args.xdmf:
        print(f"xdmf               {write_xdmf(args.history, overwrite=args.overwrite)}")
    return 0


def _vtu_paths(out, stem, n_time):
    """The frame files export_vtk writes (names as in :func:`flowstruct.vtk.export_vtk`)."""
    width = max(4, len(str(n_time - 1)))
    return [Path(out) / f"{stem}_{k:0{width}d}.vtu" for k in range(n_time)]
