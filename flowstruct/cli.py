"""The ``flowstruct`` console script.

``flowstruct run ...`` and ``flowstruct scenes`` are the solver's commands (see
``python -m solver --help``); analysis commands join them here as they are written.
"""

from __future__ import annotations

import argparse

from solver import cli as solver_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flowstruct",
        description="Flow-structure detection in SPH: simulate scenes and analyse histories.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="simulate a scene and write its particle history")
    solver_cli.add_run_arguments(p_run)
    p_run.set_defaults(func=solver_cli.run_command)
    p_sc = sub.add_parser("scenes", help="list the bundled scenes")
    p_sc.set_defaults(func=solver_cli.scenes_command)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
