"""flowstruct: flow-structure analysis of SPH particle histories.

Particle histories written by the solver (see ``data_schema.md``) are read with
:func:`open_history` into an :class:`xarray.Dataset` with dimensions ``time``,
``particle`` and ``space``; :func:`from_arrays` builds the same Dataset from
in-memory arrays.

Analysis: :func:`velocity_gradient` (the VGT, eq. 27 or its first-order-consistent
correction), :func:`smooth_vgt` (eq. 28), :func:`normalise_vgt` (eq. 29),
:func:`invariants` (P, Q, R and Delta, eqs. 3-20), :func:`classify_flow` (Fig. 9) and
:func:`classify_topology` (Table I, Fig. 1); vortex criteria :func:`vorticity`,
:func:`q_criterion`, :func:`lambda2`, :func:`swirling_strength` and :func:`okubo_weiss`
(:mod:`flowstruct.criteria`); :func:`velocity_gradient_at`, the velocity and VGT
interpolated at arbitrary points such as passive tracers (:mod:`flowstruct.interpolate`);
:func:`pick_core`, the core of a candidate structure chosen from the classification.

Lagrangian measures (section IV): :func:`make_pairs`, :func:`relative_dispersion`
(eq. 30), :func:`pair_ftle` (eq. 31), :func:`group_invariants` (Figs. 12, 14) and FTLE fields
from the particles' own flow map, :func:`ftle_field` (:mod:`flowstruct.ftle`), validated on
the closed-form flows of :mod:`flowstruct.analytic_flows` (:func:`advect` through the
:func:`double_gyre` or a :func:`linear_flow`).

Batch and sweeps: :func:`reduce_histories` (many histories -> Q-R PDFs and moments over
eps_A, frame by frame in bounded memory, dask or dask.distributed), :func:`run_sweep` /
:func:`analyse_sweep` (solver runs over alpha in parallel, analysis over eps_A: Figs. 6-7)
and :func:`variance_trend`.

Other codes' output: :func:`open_history` tells the format from the files' contents and
calls :func:`open_pysph` (PySPH HDF5/npz), :func:`open_dualsphysics` (DualSPHysics .bi4,
PartVTK VTK/CSV) or :func:`open_vtk_xml` (VTK XML series); :func:`write_history` writes
any of them as a history (``flowstruct convert``); ParaView: :func:`export_vtk` (VTU + .pvd),
:func:`write_xdmf`.
Importing the package also registers the
``ds.flowstruct`` accessor (:mod:`flowstruct.accessor`).
"""

import os as _os
import signal as _signal
import sys as _sys


def _interrupted_at_start_up(signum, frame):  # pragma: no cover - a subprocess's exit
    """Ctrl-C while the ``flowstruct`` program imports the toolkit: one line, exit 130.

    Nothing is open or written yet, so the process ends at once (a KeyboardInterrupt
    raised inside numba's or xarray's imports would print a traceback, or be swallowed by
    a callback and lost). :func:`flowstruct.cli.main` puts Python's handler back.
    """
    _os.write(2, b"\ninterrupted\n")
    _os._exit(130)


def _started_as_program() -> bool:
    """Whether this process is the ``flowstruct`` console script (or ``python -m
    flowstruct.cli``) starting, rather than a program importing the toolkit."""
    argv = getattr(_sys, "orig_argv", None) or _sys.argv
    if "-m" in argv[:-1]:
        return argv[argv.index("-m") + 1] in ("flowstruct.cli", "flowstruct")
    return bool(_sys.argv) and _os.path.basename(_sys.argv[0]) in ("flowstruct",
                                                                   "flowstruct.exe")


if _started_as_program() and _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
    _signal.signal(_signal.SIGINT, _interrupted_at_start_up)

from . import (  # noqa: F401  (modules)
    accessor,
    analytic_flows,
    ftle,
    lagrangian,
    plot_lagrangian,
)
from .analytic_flows import advect, double_gyre, linear_flow
from .batch import reduce_histories
from .classify import classify_flow, classify_topology, trapping_region
from .criteria import lambda2, okubo_weiss, q_criterion, swirling_strength, vorticity
from .ftle import ftle_field, ftle_from_flow_map
from .interpolate import velocity_gradient_at
from .invariants import invariants
from .io import HistoryFormatError, from_arrays, open_history
from .lagrangian import (
    group_invariants,
    group_vgt,
    make_pairs,
    pair_ftle,
    pair_separation,
    relative_dispersion,
)
from .pdf import delta_zero_curve, qr_moments, qr_pdf
from .convert import write_history
from .readers import IncompleteOutputError, open_dualsphysics, open_pysph, open_vtk_xml
from .structures import pick_core
from .sweep import analyse_sweep, run_sweep, variance_trend
from .vgt import normalise_vgt, smooth_vgt, velocity_gradient
from .vtk import export_vtk, write_xdmf

__all__ = [
    "HistoryFormatError",
    "IncompleteOutputError",
    "advect",
    "analyse_sweep",
    "classify_flow",
    "classify_topology",
    "delta_zero_curve",
    "double_gyre",
    "export_vtk",
    "from_arrays",
    "ftle_field",
    "ftle_from_flow_map",
    "group_invariants",
    "group_vgt",
    "invariants",
    "lambda2",
    "linear_flow",
    "make_pairs",
    "normalise_vgt",
    "okubo_weiss",
    "open_dualsphysics",
    "open_history",
    "open_pysph",
    "open_vtk_xml",
    "pair_ftle",
    "pair_separation",
    "pick_core",
    "q_criterion",
    "qr_moments",
    "qr_pdf",
    "reduce_histories",
    "relative_dispersion",
    "run_sweep",
    "smooth_vgt",
    "swirling_strength",
    "trapping_region",
    "variance_trend",
    "velocity_gradient",
    "velocity_gradient_at",
    "vorticity",
    "write_history",
    "write_xdmf",
]

# -- flow structures as objects: labels, properties, tracks and LAVD eddies
# (structure_labels.py, structure_properties.py, structure_tracks.py, lavd.py,
# structure_output.py; plot_structures.py holds plot_structure_tracks)
from .lavd import lavd, lavd_eddies
from .structure_labels import label_structures
from .structure_output import write_structures
from .structure_properties import structure_properties
from .structure_tracks import track_structures

__all__ += ["label_structures", "lavd", "lavd_eddies", "structure_properties",
            "track_structures", "write_structures"]
