"""Options shared by the commands: the output and ``--overwrite``, ``--no-progress``, the
VGT's ``--eps-A`` and ``--method``; for ``flowstruct pdf`` and ``flowstruct sweep`` the
reduction's (eps_A, VGT method, frames, bins) and the dask.distributed cluster's.

Every count has its bound in :data:`solver.core.limits.LIMITS` (stated in ``--help``),
checked by :func:`check_counts`, which :func:`flowstruct.cli.main` calls on every command's
arguments before anything else (before inputs are detected or converted)."""

from __future__ import annotations

from solver.core import limits
from solver.core.limits import bound_text

from ..batch.reduce import make_client, parse_frames
from ..io.checks import check_analysis, check_bins, check_eps_count, check_iterations
from ..eulerian.pdf import Q_RANGE, R_RANGE


def add_output_arguments(parser, metavar, help, *, flag="--out", replaced="the outputs"):
    """The required output ``flag`` (``--out`` or ``--out-dir``) and ``--overwrite``
    (``replaced``: what it replaces, in its help)."""
    parser.add_argument(flag, required=True, metavar=metavar, help=help)
    parser.add_argument("--overwrite", action="store_true",
                        help=f"replace {replaced} if they exist (without it they are refused "
                             "before any work)")


def add_progress_argument(parser, help="no progress bar") -> None:
    """``--no-progress``."""
    parser.add_argument("--no-progress", action="store_true", help=help)


def add_method_argument(parser) -> None:
    """``--method``: the VGT estimate (:func:`flowstruct.velocity_gradient`)."""
    parser.add_argument("--method", choices=["corrected", "sph"], default="corrected",
                        help="VGT estimate (default: corrected)")


def add_vgt_arguments(parser) -> None:
    """One ``--eps-A`` (eq. 28) and ``--method``, for the commands that analyse one
    history (``analyse``, ``structures``, ``export-vtk``)."""
    parser.add_argument("--eps-A", type=float, default=0.5, dest="eps_A",
                        help="VGT smoothing coefficient of eq. 28 (default 0.5)")
    add_method_argument(parser)


def add_cluster_arguments(parser) -> None:
    """``--scheduler``, ``--workers``, ``--threads-per-worker``, ``--memory-limit``."""
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="a dask.distributed scheduler address (tcp://host:8786); "
                             "default: see --workers")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="start a local dask.distributed cluster of N worker processes "
                             f"({bound_text('--workers')})")
    parser.add_argument("--threads-per-worker", type=int, default=1, metavar="N",
                        help="threads (dask and numba) of each local worker (default 1, "
                             f"{bound_text('--threads-per-worker')})")
    parser.add_argument("--memory-limit", default="auto", metavar="SIZE",
                        help="memory limit of each local worker, e.g. 2GB (default: "
                             "the machine's memory shared out)")


def add_analysis_arguments(parser) -> None:
    """The reduction's options (:func:`flowstruct.batch.reduce.reduce_histories`)."""
    parser.add_argument("--eps-A", dest="eps_A", type=float, nargs="+",
                        default=[0.0, 0.25, 0.5], metavar="EPS",
                        help="VGT smoothing coefficients of eq. 28 (default: 0 0.25 0.5; "
                             f"{bound_text('--eps-A')} values)")
    add_method_argument(parser)
    parser.add_argument("--iterations", type=int, default=1,
                        help=f"smoothing passes (default 1, {bound_text('--iterations')})")
    parser.add_argument("--frames", metavar="SPEC",
                        help="frames of each history: START:STOP[:STEP], K or K1,K2,... "
                             "(default: all; negative from the end, written "
                             "--frames=-10: when it starts with '-')")
    parser.add_argument("--time-range", type=float, nargs=2, metavar=("T0", "T1"),
                        help="only frames with T0 <= time <= T1 [s]")
    parser.add_argument("--bins", type=int, nargs="+", default=[100], metavar="N",
                        help="bins along Q and R: N, or NQ NR (default 100, "
                             f"{bound_text('--bins')} each)")
    parser.add_argument("--q-range", type=float, nargs=2, metavar=("LO", "HI"),
                        help=f"Q range (default {Q_RANGE[0]:g} {Q_RANGE[1]:g})")
    parser.add_argument("--r-range", type=float, nargs=2, metavar=("LO", "HI"),
                        help=f"R range (default {R_RANGE[0]:g} {R_RANGE[1]:g})")
    add_progress_argument(parser)


def analysis_options(args) -> dict:
    """``reduce_histories`` keywords from the parsed ``add_analysis_arguments`` options,
    checked (:func:`flowstruct.io.checks.check_analysis`: ``--iterations -1`` is refused),
    every count against its bound (:mod:`solver.core.limits`) before any work."""
    check_analysis(args.eps_A, args.iterations, args.method, names=("--eps-A", "--iterations"))
    if len(args.bins) not in (1, 2):
        raise ValueError(f"--bins takes N or NQ NR, got {args.bins}")
    check_counts(args)
    bins = args.bins[0] if len(args.bins) == 1 else tuple(args.bins)
    rng = None
    if args.q_range or args.r_range:
        rng = (tuple(args.q_range or Q_RANGE), tuple(args.r_range or R_RANGE))
    return {"eps_A": args.eps_A, "method": args.method, "iterations": args.iterations,
            "frames": None if args.frames is None else parse_frames(args.frames),
            "time_range": None if args.time_range is None else tuple(args.time_range),
            "bins": bins, "range": rng, "progress": not args.no_progress}


def check_counts(args):
    """Every count option of any command within its bound (:mod:`solver.core.limits`):
    ``--iterations``, ``--bins``, ``--eps-A`` (how many), ``--workers``,
    ``--threads-per-worker``, ``--min-particles`` and ``sweep``'s runs (``--param``: the
    product of the value counts). One ValueError line naming the option, value and bound."""
    if getattr(args, "iterations", None) is not None:
        check_iterations(args.iterations, "--iterations")
    for n in getattr(args, "bins", None) or ():
        check_bins(n, "--bins")
    if isinstance(getattr(args, "eps_A", None), list):  # pdf and sweep: several
        check_eps_count(len(args.eps_A), "--eps-A")
    if (getattr(args, "min_particles", None) or 0) > limits.MAX_MIN_PARTICLES:
        # the upper bound here; below 1: the command's own message (flowstruct.cli.structures)
        limits.check_count("--min-particles", args.min_particles, limits.MAX_MIN_PARTICLES, 1)
    if getattr(args, "workers", None) is not None:
        limits.check_count("--workers", args.workers, limits.MAX_WORKERS, 1)
    if getattr(args, "threads_per_worker", None) is not None:
        limits.check_count("--threads-per-worker", args.threads_per_worker,
                           limits.MAX_THREADS, 1)
    if getattr(args, "param", None):
        from ..batch.sweep import parse_param

        runs = 1
        for text in args.param:
            runs *= len(parse_param(text)[1])
        if runs > limits.MAX_SWEEP_RUNS:
            raise ValueError(f"--param: {runs} runs (the product of the values given), over "
                             f"the bound of {limits.MAX_SWEEP_RUNS} "
                             "(solver.core.limits.MAX_SWEEP_RUNS)")


def client_from_args(args):
    """A client for ``--scheduler`` / ``--workers``, or None (threaded scheduler)."""
    if args.scheduler or args.workers:
        return make_client(args.scheduler, args.workers, args.threads_per_worker,
                           args.memory_limit)
    return None
