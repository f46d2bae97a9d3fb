"""``flowstruct structures HISTORY --kind rotation --out structures.nc``: the flow structures
of a history, labelled, measured and tracked (:func:`flowstruct.write_structures`;
``docs/method.md`` §7)."""

from __future__ import annotations

from .inputs import add_input_arguments
from .options import add_output_arguments, add_progress_argument, add_vgt_arguments


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct structures``."""
    from solver.core.limits import bound_text

    add_input_arguments(parser)  # any format, --format, --reader-option (.inputs)
    add_output_arguments(parser, "FILE.nc",
                         "the labels, properties and tracks to write (netCDF, CF-style); "
                         "the figure goes beside it as FILE.png",
                         replaced="FILE.nc and FILE.png")
    parser.add_argument("--kind", default="rotation",
                        help="'rotation', 'strain', or a Fig. 9 / Table I class name "
                             "(default: rotation)")
    add_vgt_arguments(parser)
    parser.add_argument("--min-particles", type=int, default=None,
                        help="smallest structure kept (default: 8 in 2D, 27 in 3D; "
                             f"{bound_text('--min-particles')})")
    parser.add_argument("--threshold", type=float, default=0.5,
                        help="overlap fraction that links structures of consecutive frames "
                             "(shared / smaller; default 0.5)")
    parser.add_argument("--no-figure", action="store_true")
    add_progress_argument(parser, "no progress (by default: the frames labelled, on stderr)")


def command(args) -> int:
    """Label, measure, track; print the outputs. Errors: :func:`flowstruct.cli.main`."""
    from pathlib import Path

    from ..io.checks import check_analysis, refuse_overwrite
    from ..structures.output import write_structures

    check_analysis([args.eps_A], 1, args.method)
    if args.min_particles is not None and args.min_particles < 1:
        raise ValueError(f"--min-particles must be at least 1, got {args.min_particles}")
    if args.min_particles is not None:  # the bound of solver.core.limits, before any work
        from solver.core.limits import MAX_MIN_PARTICLES, check_count

        check_count("--min-particles", args.min_particles, MAX_MIN_PARTICLES, 1)
    if not 0.0 < args.threshold <= 1.0:
        raise ValueError(f"--threshold must be in (0, 1], got {args.threshold}")
    outputs = {"--out": Path(args.out)}
    if not args.no_figure:
        outputs["figure"] = Path(args.out).with_suffix(".png")
    refuse_overwrite(outputs, [args.history], overwrite=args.overwrite)
    written = write_structures(args.history, args.out, kind=args.kind, eps_A=args.eps_A,
                               method=args.method, min_particles=args.min_particles,
                               threshold=args.threshold, figure=not args.no_figure,
                               overwrite=args.overwrite, progress=not args.no_progress)
    for name, path in written.items():
        if path is not None:
            print(f"{name:18s} {path}")
    return 0
