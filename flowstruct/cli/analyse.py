"""``flowstruct analyse HISTORY --out-dir DIR``: classify a history's flow
(:func:`flowstruct.batch.analyse.analyse_history`)."""

from __future__ import annotations

import argparse

from .inputs import add_input_arguments
from .options import add_output_arguments, add_progress_argument, add_vgt_arguments


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct analyse``."""
    add_input_arguments(parser)  # any format, --format, --reader-option (.inputs)
    add_output_arguments(parser, "DIR", "the folder of the outputs", flag="--out-dir")
    add_vgt_arguments(parser)
    parser.add_argument("--frame", type=int, default=-1,
                        help="frame shown in the class figure (default: the last; -N to "
                             "N - 1 for a history of N frames, checked before any work)")
    parser.add_argument("--bins", type=_bins_value, nargs="+", default=["auto"],
                        metavar="N",
                        help="Q-R PDF bins along Q and R: auto, N, or NQ NR (default auto: "
                             "the bin count follows the sample count, "
                             "flowstruct.eulerian.pdf.auto_bins)")
    parser.add_argument("--no-figures", action="store_true")
    add_progress_argument(parser, "no progress bar (by default one on stderr: a bar on a "
                                  "terminal, a line every 10%% or 30 s in a log)")


def _bins_value(text):
    """``auto`` or a whole number (its bound: :func:`flowstruct.cli.options.check_counts`)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto or a whole number, got {text!r}") \
            from None


def _bins(values):
    """``--bins``' values as :func:`flowstruct.batch.analyse.analyse_history` takes them."""
    if len(values) not in (1, 2) or ("auto" in values and len(values) != 1):
        raise ValueError(f"--bins takes auto, N or NQ NR, got {' '.join(map(str, values))}")
    return values[0] if len(values) == 1 else tuple(values)


def command(args) -> int:
    """Run the chain; print each output's name and path. Errors: :func:`flowstruct.cli.main`."""
    from ..batch.analyse import analyse_history

    outputs = analyse_history(args.history, args.out_dir, eps_A=args.eps_A,
                              method=args.method, frame=args.frame,
                              figures=not args.no_figures, overwrite=args.overwrite,
                              progress=not args.no_progress, bins=_bins(args.bins))
    for name, path in outputs.items():
        print(f"{name:18s} {path}")
    return 0
