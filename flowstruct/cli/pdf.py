"""``flowstruct pdf FILE... --out PDF.nc``: many histories to Q-R joint PDFs and moments
over eps_A, frame by frame in bounded memory (:func:`flowstruct.batch.reduce.reduce_histories`)."""

from __future__ import annotations

from ..batch.reduce import close_client, reduce_histories, summary_table, write_netcdf
from ..io.checks import no_usable_data, refuse_overwrite
from .inputs import add_input_arguments
from .options import (
    add_analysis_arguments,
    add_cluster_arguments,
    add_output_arguments,
    analysis_options,
    client_from_args,
)


#: The command's description in its ``--help``.
DESCRIPTION = ("Reduce particle histories to Q-R joint PDFs of the normalised VGT and their "
               "moments (variance of R: Fig. 7), one per history and eps_A, frame by frame "
               "in bounded memory.")


def add_arguments(parser) -> None:
    """The command-line arguments of ``flowstruct pdf``."""
    add_input_arguments(parser, "files", nargs="+", what="3D particle histories")
    add_output_arguments(parser, "PDF.nc", "the reduced Dataset to write (netCDF)",
                         replaced="PDF.nc")
    add_analysis_arguments(parser)
    add_cluster_arguments(parser)


def command(args) -> int:
    """Reduce, write ``--out``, print the table. 2: bad input; 1: a frame failed (one
    ``error:`` line, :func:`flowstruct.cli.main`)."""
    options = analysis_options(args)
    refuse_overwrite({"--out": args.out}, args.files, overwrite=args.overwrite)
    client = None
    try:
        client = client_from_args(args)
        if client is not None:
            options["numba_threads"] = args.threads_per_worker
        ds = reduce_histories(args.files, client=client, **options)
    finally:
        if client is not None:
            close_client(client)
    require_samples(ds)
    write_netcdf(ds, args.out, overwrite=args.overwrite)
    print(summary_table(ds))
    print(f"wrote {args.out}")
    return 0


def require_samples(ds):
    """A run without one finite (Q, R) sample for any eps_A is an error, not NaN moments."""
    empty = ds["count"].sum("eps_A").values == 0
    if empty.any():
        raise no_usable_data(str(ds["history"].values[empty.argmax()]))
