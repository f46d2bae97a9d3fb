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
(:mod:`flowstruct.eulerian.criteria`); :func:`velocity_gradient_at`, the velocity and VGT
interpolated at arbitrary points such as passive tracers
(:mod:`flowstruct.gradients.interpolate`);
:func:`pick_core`, the core of a candidate structure chosen from the classification.

Lagrangian measures (section IV): :func:`make_pairs`, :func:`relative_dispersion`
(eq. 30), :func:`pair_ftle` (eq. 31), :func:`group_invariants` (Figs. 12, 14) and FTLE fields
from the particles' own flow map, :func:`ftle_field` (:mod:`flowstruct.lagrangian.ftle`),
validated on the closed-form flows of :mod:`flowstruct.lagrangian.analytic_flows` (:func:`advect` through the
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

The parts are subpackages, each importable on its own: :mod:`flowstruct.io` (reading,
checking and converting histories), :mod:`flowstruct.gradients` (the VGT),
:mod:`flowstruct.eulerian` (invariants, classes, criteria, PDFs),
:mod:`flowstruct.lagrangian`, :mod:`flowstruct.structures`, :mod:`flowstruct.batch`
(reductions, sweeps, ``analyse``), :mod:`flowstruct.plot`, :mod:`flowstruct.export`
(ParaView) and :mod:`flowstruct.cli`. Each public name is declared once, where it is
defined (:func:`flowstruct.api.public`); ``__all__``, the parts' ``__all__``, the
``ds.flowstruct`` accessor (:mod:`flowstruct.accessor`, registered on import) and the
derived fields of ``export-vtk`` are made from those declarations.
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

# The public names are declared where they are defined (flowstruct.api.public); importing
# the parts declares them, and __all__, this namespace, the accessor and export-vtk's
# derived fields are made from those declarations.
import solver.core  # noqa: E402,F401  (first: numba's cache keyed by source, solver.core.numba_cache)
from . import api, io, gradients  # noqa: E402

from . import batch, eulerian, export, lagrangian, plot, structures  # noqa: E402,F401
from . import accessor  # noqa: E402,F401  (registers ds.flowstruct, from the declarations)
from .lagrangian import analytic_flows, ftle  # noqa: E402,F401  (modules, as before)
from .plot import lagrangian as plot_lagrangian  # noqa: E402,F401  (the module's old name)

globals().update(api.objects())
__all__ = sorted(api.names())
