"""The ``flowstruct`` console script.

``flowstruct run ...`` and ``flowstruct scenes`` are the solver's commands (see
``python -m solver --help``); ``flowstruct analyse HISTORY --out-dir DIR`` runs the
Eulerian chain on a history (:func:`flowstruct.analyse.analyse_history`).
"""

from __future__ import annotations

import argparse
import sys

#: Commands that are the solver's own (``python -m solver``), reached through its public
#: entry point :func:`solver.main`.
SOLVER_COMMANDS = {"run": "simulate a scene and write its particle history",
                   "scenes": "list the bundled scenes"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flowstruct",
        description="Flow-structure detection in SPH: simulate scenes and analyse histories.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in SOLVER_COMMANDS.items():  # listed here, parsed by solver.main
        sub.add_parser(name, help=help_text, add_help=False)
    p_an = sub.add_parser(
        "analyse", help="classify a history's flow; write invariants, classes, the Q-R PDF "
                        "(3D) and figures")
    p_an.add_argument("history", help="a particle history (netCDF, data_schema.md)")
    p_an.add_argument("--out-dir", required=True, metavar="DIR")
    p_an.add_argument("--eps-A", type=float, default=0.5, dest="eps_A",
                      help="VGT smoothing coefficient of eq. 28 (default 0.5)")
    p_an.add_argument("--method", choices=["corrected", "sph"], default="corrected",
                      help="VGT estimate (default: corrected)")
    p_an.add_argument("--frame", type=int, default=-1,
                      help="frame shown in the class figure (default: the last)")
    p_an.add_argument("--no-figures", action="store_true")
    p_an.set_defaults(func=analyse_command)
    # Commands that live beside their implementation: each module provides
    # add_arguments(parser) and command(args) -> exit status.
    from . import batch, sweep, vtk

    for name, module, help_text in _MODULE_COMMANDS:
        module = {"batch": batch, "sweep": sweep, "vtk": vtk}[module]
        p = sub.add_parser(name, help=help_text)
        module.add_arguments(p)
        p.set_defaults(func=module.command)
    return parser


_MODULE_COMMANDS = (
    ("pdf", "batch", "reduce many histories to Q-R PDFs and moments over eps_A (netCDF)"),
    ("sweep", "sweep", ("run a scene over solver parameters in parallel (dask.distributed) "
                        "and analyse the runs over eps_A")),
    ("export-vtk", "vtk", ("write a history as VTK point files and a .pvd time series for "
                           "ParaView, with derived fields")),
)


def analyse_command(args) -> int:
    import sys

    from .analyse import analyse_history
    from .io import HistoryFormatError

    try:
        outputs = analyse_history(args.history, args.out_dir, eps_A=args.eps_A,
                                  method=args.method, frame=args.frame,
                                  figures=not args.no_figures)
    except (HistoryFormatError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, path in outputs.items():
        print(f"{name:18s} {path}")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SOLVER_COMMANDS:
        import solver

        return solver.main(argv, prog="flowstruct")
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
