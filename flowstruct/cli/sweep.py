"""``flowstruct sweep SCENE --param KEY=V1,V2,... --out-dir DIR``: a scene run over
solver parameters in parallel, the runs reduced over eps_A (:mod:`flowstruct.batch.sweep`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from solver.core.output_guard import OutputRefused

from ..batch.reduce import (FrameReductionError, close_client, make_client, summary_table,
                            write_netcdf)
from ..io import HistoryFormatError
from ..batch.sweep import (
    analyse_sweep,
    check_sweep,
    figure_paths,
    parse_param,
    run_sweep,
    sweep_figures,
)
from .options import add_analysis_arguments, add_cluster_arguments, analysis_options


#: The command's description in its ``--help``.
DESCRIPTION = (
    "Run a scene for every value of one or more scene parameters in parallel "
    "(dask.distributed: a local cluster of processes, or --scheduler), then reduce the "
    "histories to Q-R PDFs and moments over eps_A (Figs. 6-7). Writes the histories, "
    "DIR/sweep.nc and the figures.")


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct sweep``."""
    from solver.core.limits import bound_text

    parser.add_argument("scene", help="a bundled scene name or a path to a .toml")
    parser.add_argument("--param", action="append", required=True, metavar="KEY=V1,V2,...",
                        help="a scene parameter and its values, e.g. "
                             "numerics.alpha=0.05,0.1,0.3 (repeatable: outer product; "
                             f"{bound_text('--param')} runs)")
    parser.add_argument("--out-dir", required=True, metavar="DIR")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a scene value for every run "
                                                  "(repeatable), e.g. --set spacing=0.08")
    parser.add_argument("--no-analysis", action="store_true",
                        help="only run the scene (no sweep.nc, no figures)")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace histories, sweep.nc and figures that exist in DIR "
                             "(a history when its run completes); without it they are "
                             "refused before any run")
    add_analysis_arguments(parser)
    add_cluster_arguments(parser)


def command(args) -> int:
    """Run, reduce, write DIR/sweep.nc and the figures. 2: bad input; 1: a run failed."""
    from solver import SceneError, parse_override

    try:
        params = dict(parse_param(p) for p in args.param)
        overrides = dict(parse_override(item) for item in args.overrides)
        options = analysis_options(args)
    except (ValueError, SceneError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    client = None
    try:  # the outputs before a cluster is started
        check_sweep(args.scene, params, args.out_dir, overrides=overrides,
                    overwrite=args.overwrite, outputs=_outputs(args, params))
        client = make_client(args.scheduler, _workers(args, params), args.threads_per_worker,
                             args.memory_limit)
        runs = run_sweep(args.scene, params, args.out_dir, overrides=overrides, client=client,
                         threads_per_worker=args.threads_per_worker,
                         progress=options["progress"], overwrite=args.overwrite,
                         outputs=_outputs(args, params))
        for p in runs["history"].values.ravel():
            print(f"history  {p}")
        if args.no_analysis:
            return 0
        ds = analyse_sweep(runs, client=client, numba_threads=args.threads_per_worker,
                           **options)
    except (SceneError, FileNotFoundError, HistoryFormatError, ValueError,
            OutputRefused) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (RuntimeError, FrameReductionError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    finally:
        if client is not None:
            close_client(client)
    _write_results(ds, args)
    return 0


def _outputs(args, params):
    """The command's files besides the histories: DIR/sweep.nc and, for one parameter,
    the figures (none with --no-analysis)."""
    if args.no_analysis:
        return []
    paths = [Path(args.out_dir) / "sweep.nc"]
    if not args.no_figures and len(params) == 1:
        paths += list(figure_paths(args.out_dir).values())
    return paths


def _workers(args, params):
    """``--workers``; else, for a local cluster, one per run up to the cores' share."""
    if args.scheduler or args.workers is not None:
        return args.workers
    n_points = int(np.prod([len(v) for v in params.values()]))
    return max(1, min(n_points, (os.cpu_count() or 1) // args.threads_per_worker))


def _write_results(ds, args):
    """DIR/sweep.nc, the table and, for one parameter, the figures; each path printed."""
    out = write_netcdf(ds, Path(args.out_dir) / "sweep.nc", overwrite=args.overwrite)
    params_dims = [d for d in ds.R_var.dims if d != "eps_A"]
    print(summary_table(ds, dims=params_dims))
    print(f"sweep    {out}")
    if not args.no_figures and len(params_dims) == 1:
        for name, path in sweep_figures(ds, args.out_dir, overwrite=args.overwrite).items():
            print(f"{name:8s} {path}")
