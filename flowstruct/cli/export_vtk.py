"""``flowstruct export-vtk HISTORY --out DIR``: VTU point files and a ``.pvd`` time series
for ParaView, with derived fields (:func:`flowstruct.vtk.export_vtk`)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..vtk import DEFAULT_FIELDS, DERIVED_FIELDS, PLAIN_FIELDS, export_vtk, parse_fields, write_xdmf


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct export-vtk``."""
    parser.add_argument("history", help="a particle history (netCDF, data_schema.md)")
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


def command(args) -> int:
    """Export; print the .pvd (and .xdmf) path. 2: a bad history or field list."""
    from ..io import HistoryFormatError, open_history

    try:
        fields = parse_fields(args.fields)
        ds = open_history(args.history, chunks={"time": 1})
    except (HistoryFormatError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        pvd = export_vtk(ds, args.out, fields=fields, eps_A=args.eps_A, method=args.method,
                         stem=Path(args.history).stem, progress=not args.no_progress)
    finally:
        ds.close()
    print(f"pvd                {pvd}")
    if args.xdmf:
        print(f"xdmf               {write_xdmf(args.history)}")
    return 0
