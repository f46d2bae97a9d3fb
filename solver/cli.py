"""Command line: ``python -m solver run SCENE --out FILE.nc [--set key=value ...]``.

The same commands are reachable as ``flowstruct run`` / ``flowstruct scenes``.
"""

from __future__ import annotations

import argparse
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
    parser.add_argument("--backend", default="cpu", choices=["cpu", "cuda"],
                        help="where to compute (default: cpu; cuda needs an NVIDIA GPU)")
    parser.add_argument("--threads", type=int, default=None,
                        help="CPU threads (default: all cores)")
    parser.add_argument("--summary-json", metavar="FILE",
                        help="also write the run summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_command(args) -> int:
    from .integrator import SimulationError
    from .runner import run
    from .scene import SceneError, load_scene, parse_override

    try:
        overrides = dict(parse_override(item) for item in args.overrides)
        scene = load_scene(args.scene, overrides=overrides)
    except SceneError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        summary = run(scene, args.out, backend=args.backend, threads=args.threads,
                      progress=not args.no_progress, summary_json=args.summary_json)
    except SimulationError as err:
        print(f"error: {err}", file=sys.stderr)
        summary = getattr(err, "summary", None)
        if summary is not None:
            print(summary, file=sys.stderr)
            print(f"the history up to the last good step is in {args.out}", file=sys.stderr)
        return 1
    except RuntimeError as err:  # e.g. --backend cuda without a usable GPU
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        summary = getattr(err, "summary", None)
        print(f"\n{summary.message if summary else 'interrupted'}", file=sys.stderr)
        return 130
    print(summary)
    return 0


def scenes_command(args) -> int:
    from .scene import list_scenes

    for name, description in list_scenes():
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
    """The solver's command line (``run``, ``scenes``); ``prog`` names it in messages."""
    args = build_parser(prog).parse_args(argv)
    return args.func(args)
