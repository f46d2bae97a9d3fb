"""The ``ds.flowstruct`` accessor: the toolkit's functions as methods of a history.

Importing :mod:`flowstruct` registers it, so that::

    A = ds.flowstruct.velocity_gradient()            # same as velocity_gradient(ds)
    A = ds.flowstruct.smooth_vgt(A, eps_A=0.5)
    inv = ds.flowstruct.invariants()                 # VGT, then eq. 17-20 invariants
    cls = ds.flowstruct.classify_flow()
    pdf = ds.flowstruct.qr_pdf(bins=100)             # Q-R PDF of the normalised VGT
    q = ds.flowstruct.q_criterion()                  # VGT, then Hunt et al.'s Q
    at = ds.isel(time=-1).flowstruct.velocity_gradient_at(points)   # passive tracers
    ftle = ds.flowstruct.ftle_field(0.0, 1.0)        # FTLE of the particles' flow map
"""

from __future__ import annotations

import xarray as xr

from .eulerian import criteria
from .eulerian.classify import classify_flow, classify_topology, trapping_region
from .gradients.interpolate import velocity_gradient_at
from .eulerian.invariants import invariants
from .eulerian.pdf import qr_moments, qr_pdf
from .gradients.vgt import smooth_vgt, velocity_gradient


@xr.register_dataset_accessor("flowstruct")
class FlowstructAccessor:
    """Flow-structure analysis of a particle-history Dataset (``open_history`` layout)."""

    def __init__(self, ds):
        self._ds = ds

    def velocity_gradient(self, method="corrected", include_boundary=True, **kwargs):
        """:func:`flowstruct.velocity_gradient` of this Dataset."""
        return velocity_gradient(self._ds, method=method, include_boundary=include_boundary,
                                 **kwargs)

    def smooth_vgt(self, A, eps_A, iterations=1, backend="cpu"):
        """:func:`flowstruct.smooth_vgt` of ``A`` on this Dataset's particles (eq. 28)."""
        return smooth_vgt(A, self._ds, eps_A, iterations=iterations, backend=backend)

    def invariants(self, A=None, compressible=True, **kwargs):
        """:func:`flowstruct.invariants` of ``A`` (default: this Dataset's VGT, computed
        with ``**kwargs`` passed to :func:`flowstruct.velocity_gradient`)."""
        backend = kwargs.get("backend", "cpu")
        if A is None:
            A = self.velocity_gradient(**kwargs)
        return invariants(A, compressible=compressible, backend=backend)

    def classify_flow(self, A=None, compressible=True, **kwargs):
        """:func:`flowstruct.classify_flow` (Fig. 9's classes) of this Dataset's VGT."""
        return classify_flow(self.invariants(A, compressible=compressible, **kwargs))

    def classify_topology(self, A=None, **kwargs):
        """:func:`flowstruct.classify_topology` (Table I / Fig. 1) of this Dataset's VGT."""
        return classify_topology(self.invariants(A, **kwargs))

    def trapping_region(self, A=None, **kwargs):
        """:func:`flowstruct.trapping_region` (Okubo, eq. 10) of this Dataset's VGT."""
        return trapping_region(self.invariants(A, **kwargs))

    # -- vortex criteria (flowstruct.eulerian.criteria): A given, or this Dataset's VGT -----------

    def _vgt(self, A, kwargs):
        return self.velocity_gradient(**kwargs) if A is None else A

    def vorticity(self, A=None, **kwargs):
        """:func:`flowstruct.vorticity` of ``A`` (default: this Dataset's VGT, computed
        with ``**kwargs`` passed to :func:`flowstruct.velocity_gradient`)."""
        return criteria.vorticity(self._vgt(A, kwargs))

    def q_criterion(self, A=None, **kwargs):
        """:func:`flowstruct.q_criterion` (Hunt et al. 1988) of this Dataset's VGT."""
        return criteria.q_criterion(self._vgt(A, kwargs))

    def lambda2(self, A=None, **kwargs):
        """:func:`flowstruct.lambda2` (Jeong & Hussain 1995) of this Dataset's VGT."""
        return criteria.lambda2(self._vgt(A, kwargs))

    def swirling_strength(self, A=None, **kwargs):
        """:func:`flowstruct.swirling_strength` (Zhou et al. 1999) of this Dataset's VGT."""
        return criteria.swirling_strength(self._vgt(A, kwargs))

    def okubo_weiss(self, A=None, **kwargs):
        """:func:`flowstruct.okubo_weiss` (2D) of this Dataset's VGT."""
        return criteria.okubo_weiss(self._vgt(A, kwargs))

    # -- interpolation at arbitrary points (flowstruct.gradients.interpolate) ----------------------

    def velocity_gradient_at(self, points, method="corrected", **kwargs):
        """:func:`flowstruct.velocity_gradient_at` of ``points`` in this (one-frame)
        Dataset."""
        return velocity_gradient_at(points, self._ds, method=method, **kwargs)

    # -- Q-R joint PDFs and moments (flowstruct.eulerian.pdf) --------------------------------------

    def qr_pdf(self, A=None, bins=100, dims=("particle",), range=None, density=True,
               **kwargs):
        """:func:`flowstruct.qr_pdf` of ``A`` (default: this Dataset's VGT, computed with
        ``**kwargs`` passed to :func:`flowstruct.velocity_gradient`; normalised first)."""
        return qr_pdf(self._vgt(A, kwargs), bins=bins, dims=dims, range=range,
                      density=density)

    def qr_moments(self, A=None, dims=("particle",), **kwargs):
        """:func:`flowstruct.qr_moments` (Fig. 7) of ``A`` (default: this Dataset's VGT)."""
        return qr_moments(self._vgt(A, kwargs), dims=dims)

    def pick_core(self, structure="elliptic", **kwargs):
        """:func:`flowstruct.pick_core`: the core of a candidate structure in one frame."""
        from .structures.cores import pick_core

        return pick_core(self._ds, structure, **kwargs)

    def export_vtk(self, out_dir, **kwargs):
        """:func:`flowstruct.export_vtk`: VTU files and a .pvd time series for ParaView."""
        from .export.vtk import export_vtk

        return export_vtk(self._ds, out_dir, **kwargs)

    # -- Lagrangian measures (flowstruct.lagrangian, flowstruct.lagrangian.ftle) -------------------

    def make_pairs(self, particles=None, **kwargs):
        """:func:`flowstruct.make_pairs`: couples for eqs. 30-31."""
        from .lagrangian.pairs import make_pairs
        return make_pairs(self._ds, particles, **kwargs)

    def relative_dispersion(self, pairs, squared=False):
        """:func:`flowstruct.relative_dispersion` (eq. 30) of ``pairs``."""
        from .lagrangian.pairs import relative_dispersion
        return relative_dispersion(self._ds, pairs, squared=squared)

    def pair_ftle(self, pairs):
        """:func:`flowstruct.pair_ftle` (eq. 31) of ``pairs``."""
        from .lagrangian.pairs import pair_ftle
        return pair_ftle(self._ds, pairs)

    def group_invariants(self, particles, **kwargs):
        """:func:`flowstruct.group_invariants`: group-mean invariants over time (Figs. 12, 14)."""
        from .lagrangian.pairs import group_invariants
        return group_invariants(self._ds, particles, **kwargs)

    def ftle_field(self, t0, t1, **kwargs):
        """:func:`flowstruct.ftle_field`: FTLE of the particles' flow map from t0 to t1."""
        from .lagrangian.ftle import ftle_field
        return ftle_field(self._ds, t0, t1, **kwargs)

    # -- flow structures as objects (flowstruct.structure_*, flowstruct.lavd) -------------

    def label_structures(self, kind="rotation", **kwargs):
        """:func:`flowstruct.label_structures`: connected structures of one flow class."""
        from .structures.labels import label_structures
        return label_structures(self._ds, kind, **kwargs)

    def structure_properties(self, labels, **kwargs):
        """:func:`flowstruct.structure_properties` of ``labels`` on this Dataset."""
        from .structures.properties import structure_properties
        return structure_properties(self._ds, labels, **kwargs)

    def track_structures(self, labels, **kwargs):
        """:func:`flowstruct.track_structures`: tracks and events of ``labels``."""
        from .structures.tracks import track_structures
        return track_structures(self._ds, labels, **kwargs)

    def lavd(self, t0, t1, **kwargs):
        """:func:`flowstruct.lavd`: LAVD of every particle over [t0, t1] (Haller et al.
        2016)."""
        from .lagrangian.lavd import lavd
        return lavd(self._ds, t0, t1, **kwargs)
