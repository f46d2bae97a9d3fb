"""The ``flowstruct`` console script.

``flowstruct run ...`` and ``flowstruct scenes`` are the solver's commands (see
``python -m solver --help``), handed to :func:`solver.main`; the analysis commands live
one per module here, each with ``add_arguments(parser)`` and ``command(args) -> exit
status``:

- ``flowstruct analyse HISTORY --out-dir DIR`` (:mod:`.analyse`): the Eulerian chain on a
  history (:func:`flowstruct.batch.analyse.analyse_history`);
- ``flowstruct pdf FILE... --out PDF.nc`` (:mod:`.pdf`): many histories to Q-R PDFs and
  moments (:func:`flowstruct.batch.reduce.reduce_histories`);
- ``flowstruct sweep SCENE --param KEY=V1,V2 --out-dir DIR`` (:mod:`.sweep`): solver runs
  over parameters, analysed over eps_A (:mod:`flowstruct.batch.sweep`);
- ``flowstruct export-vtk HISTORY --out DIR`` (:mod:`.export_vtk`): VTU files and a
  ``.pvd`` for ParaView (:mod:`flowstruct.export.vtk`);
- ``flowstruct structures HISTORY --out FILE.nc`` (:mod:`.structures`): labelled,
  measured and tracked flow structures (:func:`flowstruct.write_structures`).
- ``flowstruct convert INPUT... --out FILE.nc`` (:mod:`.convert`): any code's output as a
  history (:func:`flowstruct.write_history`).

Every command that reads histories takes any format, ``--format`` and ``--reader-option``
(:mod:`.inputs`).

The options shared by ``pdf`` and ``sweep`` are in :mod:`.options`.
"""

from __future__ import annotations

import argparse
import signal
import sys

from solver.core.output_guard import OutputError, OutputRefused

from . import analyse, convert, export_vtk, pdf, structures, sweep
from .inputs import reading
from .options import check_counts

#: Commands that are the solver's own (``python -m solver``), reached through its public
#: entry point :func:`solver.main`.
SOLVER_COMMANDS = {"run": "simulate a scene and write its particle history",
                   "scenes": "list the bundled scenes"}

#: The analysis commands: name, module (add_arguments, command), help line.
ANALYSIS_COMMANDS = (
    ("analyse", analyse, ("classify a history's flow; write invariants, classes, the Q-R "
                          "PDF (3D) and figures")),
    ("pdf", pdf, "reduce many histories to Q-R PDFs and moments over eps_A (netCDF)"),
    ("sweep", sweep, ("run a scene over solver parameters in parallel (dask.distributed) "
                      "and analyse the runs over eps_A")),
    ("export-vtk", export_vtk, ("write a history as VTK point files and a .pvd time series "
                                "for ParaView, with derived fields")),
    ("structures", structures, ("label, measure and track a history's flow structures "
                                "(vortices, strain regions); write them with a figure")),
    ("convert", convert, ("write any code's particle output (PySPH, DualSPHysics, VTK XML) "
                          "as a CF-1.11 particle history")),
)

#: ``flowstruct analyse``'s command, by its former name.
analyse_command = analyse.command


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flowstruct",
        description="Flow-structure detection in SPH: simulate scenes and analyse histories.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in SOLVER_COMMANDS.items():  # listed here, parsed by solver.main
        sub.add_parser(name, help=help_text, add_help=False)
    for name, module, help_text in ANALYSIS_COMMANDS:
        p = sub.add_parser(name, help=help_text,
                           description=getattr(module, "DESCRIPTION", None))
        module.add_arguments(p)
        p.set_defaults(func=module.command)
    return parser


#: Errors that mean bad input (exit 2); HistoryFormatError and UnicodeDecodeError are
#: ValueErrors; OutputRefused: an output refused before any work (it exists without
#: --overwrite, it is an input or another output, a run is writing it).
BAD_INPUT = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError,
             RecursionError, OutputRefused)
#: Other failures reported in one line (exit 1).
FAILURES = (OSError, MemoryError, RuntimeError)


def main(argv=None) -> int:
    """Run one command: 0 done, 2 bad input, 1 a failure, 130 interrupted (Ctrl-C).

    Every error of an analysis command is one ``error: ...`` line on stderr, never a
    traceback; ``run`` and ``scenes`` are :func:`solver.main`'s own.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        _python_handles_ctrl_c()
        if argv and argv[0] in SOLVER_COMMANDS:
            import solver

            return solver.main(argv, prog="flowstruct")
        args = build_parser().parse_args(argv)
        check_counts(args)  # every count within solver.core.limits, before any work
        with reading(args):  # any input format, --reader-option (flowstruct.cli.inputs)
            return args.func(args)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BAD_INPUT as err:
        print(f"error: {error_line(err)}", file=sys.stderr)
        return 2
    except FAILURES as err:
        print(f"error: {error_line(err)}", file=sys.stderr)
        return 1


def program() -> None:
    """The ``flowstruct`` console script and ``python -m flowstruct.cli``: :func:`main` on
    the command line, then the process ends with its exit status
    (:func:`solver.exit_process`: after an interrupt, 130, at once).

    Once the command is over, Ctrl-C is ignored: the interpreter, finalising, puts SIGINT's
    default action back, and a Ctrl-C then would end the process by SIGINT (status -2)
    instead of the command's status.
    """
    try:
        try:
            code = main()
        finally:  # also after argparse's SystemExit (--help, a usage error)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    except KeyboardInterrupt:  # between main's return and the line after it
        print("error: interrupted", file=sys.stderr)
        code = 130
    import solver

    solver.exit_process(code)


def _python_handles_ctrl_c() -> None:
    """Python's own Ctrl-C handler again, in place of the one that ends the process while
    the program imports the toolkit (``flowstruct._interrupted_at_start_up``)."""
    import flowstruct

    if signal.getsignal(signal.SIGINT) is flowstruct._interrupted_at_start_up:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def error_line(err) -> str:
    """``err`` as one line: its message (with its type unless it is a ValueError, a
    missing file or an output's error, whose messages say what was wrong, e.g. "no space
    left on DEVICE writing FILE"), newlines folded."""
    text = " ".join(str(err).split())
    if isinstance(err, (ValueError, FileNotFoundError, OutputError)) and text:
        return text
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
