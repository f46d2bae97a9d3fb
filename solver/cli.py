"""Command line: ``python -m solver run SCENE --out FILE.nc [--set key=value ...]``.

The same commands are reachable as ``flowstruct run`` / ``flowstruct scenes``.
"""

from __future__ import annotations

import argparse
import os
import sys


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``run``, shared with the ``flowstruct`` console script."""
    parser.add_argument("scene", help="a bundled scene name (see 'scenes') or a path to a .toml")
    parser.add_argument("--out", required=True, metavar="FILE.nc",
                        help="the particle history to write (netCDF4, CF-1.11 trajectories)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a scene value by its dotted key, e.g. --set spacing=0.05 "
                             "--set fluid.c_s=40 --set neighbours=80 (repeatable)")
    parser.add_argument("--backend", default="cpu", choices=["cpu", "cpu-gather", "cuda"],
                        help="where to compute (default: cpu; cuda needs an NVIDIA GPU; "
                             "cpu-gather runs the GPU's per-particle gathers on the CPU, to "
                             "check a GPU run bit for bit)")
    parser.add_argument("--threads", type=int, default=None,
                        help="CPU threads (default: all cores; 1 to this machine's cores, "
                             "NUMBA_NUM_THREADS)")
    parser.add_argument("--summary-json", metavar="FILE",
                        help="also write the run summary as JSON (an existing FILE is "
                             "refused without --overwrite; never FILE.nc or the scene)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--resume", action="store_true",
                        help="continue FILE.nc from its last frame to end_time (e.g. with "
                             "--set end_time=...); the same scene otherwise")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing FILE.nc and --summary-json file (when the "
                             "run completes: an interrupted or failed rerun keeps FILE.nc "
                             "and leaves its frames in FILE.partial.nc; without "
                             "--overwrite an existing file is refused)")


#: Failures that are the input's fault (exit 2), and those of a run that started (exit 1).
INPUT_ERRORS = (OSError, MemoryError, UnicodeDecodeError, RecursionError, ValueError,
                ArithmeticError)
EXIT_INPUT, EXIT_RUN, EXIT_INTERRUPTED = 2, 1, 130


def _fail(err: BaseException, code: int) -> int:
    """One ``error: ...`` line on stderr (the message, never a traceback)."""
    print(f"error: {_one_line(err)}", file=sys.stderr)
    return code


def _one_line(err: BaseException) -> str:
    if isinstance(err, RecursionError):
        return "input nested too deeply (Python's recursion limit)"
    if isinstance(err, MemoryError):
        return f"out of memory{': ' + str(err) if str(err) else ''}"
    if isinstance(err, OSError) and err.strerror and not err.filename:
        text = err.strerror  # ours: the message is the strerror, naming the path
    else:
        text = str(err) or type(err).__name__
    # Undecodable command-line bytes arrive as surrogates, which no stream can print.
    text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return " ".join(text.split())


def _load(args):
    from .scene import load_scene, parse_override

    overrides = dict(parse_override(item) for item in args.overrides)
    return load_scene(args.scene, overrides=overrides)


def run_command(args) -> int:
    from .runner import RunOptions, check_run, run

    options = RunOptions(args.backend, not args.no_progress, args.threads, args.summary_json,
                         args.overwrite, args.resume)
    try:
        scene = _load(args)
        check_run(scene, args.out, options)
    except INPUT_ERRORS as err:
        return _fail(err, EXIT_INPUT)
    try:
        summary = run(scene, args.out, backend=options.backend, threads=options.threads,
                      progress=options.progress, summary_json=options.summary_json,
                      overwrite=options.overwrite, resume=options.resume)
    except KeyboardInterrupt as err:
        summary = getattr(err, "summary", None)
        print(f"\n{summary.message if summary else 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 - every failure of a run: one line, exit 1
        return _run_failed(err)
    print(summary)
    return 0


def _run_failed(err: Exception) -> int:
    """A run that started and failed: its message, and its summary when it has one."""
    from .integrator import SimulationError

    if not isinstance(err, (SimulationError, *INPUT_ERRORS, RuntimeError)):
        raise err  # a bug: keep its traceback
    # A run that went wrong (unstable, disk full, memory) is 1; what the input or the
    # machine could not do (a tracer region without fluid, no usable GPU) is 2.
    failed = isinstance(err, (SimulationError, OSError, MemoryError))
    code = EXIT_RUN if failed else EXIT_INPUT
    _fail(err, code)
    summary = getattr(err, "summary", None)
    if summary is not None:
        print(summary, file=sys.stderr)
        if summary.frames:  # summary.out: NAME.partial.nc beside an --out it kept
            print(f"the history up to the last good frame is in {summary.out}",
                  file=sys.stderr)
    return code


def scenes_command(args) -> int:
    from .scene import list_scenes

    try:
        scenes = list_scenes()
    except INPUT_ERRORS as err:
        return _fail(err, EXIT_INPUT)
    for name, description in scenes:
        print(f"{name:18s} {description}")
    return 0


def build_parser(prog: str = "python -m solver") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="simulate a scene and write its particle history")
    add_run_arguments(p_run)
    p_run.set_defaults(func=run_command)
    p_sc = sub.add_parser("scenes", help="list the bundled scenes")
    p_sc.set_defaults(func=scenes_command)
    return parser


def main(argv=None, prog: str = "python -m solver") -> int:
    """The solver's command line (``run``, ``scenes``); ``prog`` names it in messages.

    Every failure is one ``error: ...`` line on stderr and a non-zero exit: 2 for bad input
    (the scene, an override, the paths, a run too large), 1 for a run that failed; Ctrl-C at
    any moment exits 130.
    """
    try:
        args = build_parser(prog).parse_args(argv)
        return args.func(args)
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def exit_process(code: int) -> None:
    """End the process with ``code``; after Ctrl-C (130) at once, once stdout and stderr
    are flushed (the run has already closed and put its history in place).

    Why not ``sys.exit(130)``: a KeyboardInterrupt that passed through an ``exec`` of a
    source string (numba, dataclasses and namedtuple generate code that way) sets
    CPython's "unhandled KeyboardInterrupt" flag even when it is caught later, and under
    ``python -m`` the interpreter then ends itself by SIGINT after finalising (exit status
    -2 instead of 130). ``os._exit`` skips that.
    """
    if code != EXIT_INTERRUPTED:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
