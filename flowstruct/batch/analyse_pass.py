"""The one pass of ``flowstruct analyse`` over a history's frames.

Every frame is read once and its chain computed once (docs/method.md §2-§4)::

    frame -> velocity_gradient (eq. 27, corrected) -> smooth_vgt (eq. 28)
          -> normalise_vgt (eq. 29) -> invariants (eqs. 17-20) -> classify_flow (Fig. 9)

and the frame's results feed all three outputs at once: its invariants and classes are
appended to the classes file (:class:`flowstruct.io.classes_file.ClassesFile`), its ``Q`` and
``R`` are added to the Q-R histogram counts and to the moment partials (:class:`QRSums`),
and the frame shown in the class figure keeps its classes. Memory is one frame's chain
plus the histogram; nothing is evaluated twice (a lazy graph of the whole chain was
evaluated once per output: three VGTs per frame).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import xarray as xr

from solver.core.progress import progress_bar

from ..io.checks import no_usable_data
from ..io.classes_file import ClassesFile, listed_particles
from ..eulerian.classify import classify_flow
from ..eulerian.invariants import invariants
from ..eulerian.pdf import (
    AUTO_BINS_RULE,
    auto_bins,
    coarsen_counts,
    merge_partials,
    pdf_from_counts,
    qr_bins,
    qr_partial,
)
from ..gradients import normalise_vgt, smooth_vgt, velocity_gradient


@dataclasses.dataclass(frozen=True)
class Chain:
    """What every frame computes: ``eps_A`` (eq. 28, one pass), the VGT ``method``, and
    the Q-R histogram's ``bins`` (an int, a pair, or "auto": :func:`flowstruct.auto_bins`)."""

    eps_A: float
    method: str
    bins: object = "auto"


def frame_invariants(frame, chain):
    """The chain on one frame (a numpy-backed Dataset with ``time`` of length 1): the
    invariants Dataset (``P``, ``Q``[, ``R``], ``Delta``, ``flow_class``), dims
    ``(time, particle)``, without coordinates."""
    A = velocity_gradient(frame, method=chain.method)
    A = smooth_vgt(A, frame, chain.eps_A)
    # Without its coordinates (flags, ids): the same arithmetic, no index alignment.
    bare = xr.DataArray(A.values, dims=A.dims, attrs=A.attrs)
    inv = invariants(normalise_vgt(bare))
    return inv.assign(flow_class=classify_flow(inv))


class QRSums:
    """Q-R histogram counts and moment partials over the frames (3D): counts add, the
    moments merge by Chan, Golub & LeVeque's pairwise update (:func:`flowstruct.batch.reduce`'s),
    so the result equals ``qr_pdf`` and ``qr_moments`` over ``("time", "particle")``."""

    def __init__(self, bins):
        self.bins = qr_bins(bins)
        shape = (len(self.bins.q_edges) - 1, len(self.bins.r_edges) - 1)
        self.total = {"counts": np.zeros(shape, np.int64), "moments": np.zeros(5)}

    def add(self, q, r):
        """One frame's ``Q`` and ``R`` (NaN where undefined)."""
        part = qr_partial(q, r, self.bins)
        self.total = merge_partials(self.total, part)

    def dataset(self):
        """The PDF file's Dataset: ``qr_pdf``, ``qr_counts``, the moments and the edges."""
        counts, q_edges, r_edges = self.total["counts"], self.bins.q_edges, self.bins.r_edges
        attrs = {}
        if self.bins.auto:
            counts, q_edges, r_edges = coarsen_counts(counts, q_edges, r_edges,
                                                      auto_bins(int(counts.sum())))
            attrs["bins_rule"] = AUTO_BINS_RULE
        da = xr.DataArray(counts, dims=("Q", "R"))
        pdf = pdf_from_counts(da, q_edges, r_edges)
        pdf.attrs.update(attrs, reduced_dims="time particle")
        out = pdf.to_dataset()
        out["qr_counts"] = da.assign_coords(pdf.coords).assign_attrs(
            long_name="joint histogram counts of the normalised invariants Q, R",
            units="1")
        out.update(_moments(self.total["moments"]))
        out["Q_edges"] = ("Q_edge", q_edges, {"long_name": "Q bin edges", "units": "1"})
        out["R_edges"] = ("R_edge", r_edges, {"long_name": "R bin edges", "units": "1"})
        return out, pdf


def _moments(m):
    """``Q_mean``, ``Q_var``, ``R_mean``, ``R_var`` (ddof 0) and ``count`` from the
    merged partials ``(n, Q mean, Q m2, R mean, R m2)``."""
    n = m[0]
    nan = n == 0
    values = {"Q_mean": np.nan if nan else m[1], "Q_var": np.nan if nan else m[2] / n,
              "R_mean": np.nan if nan else m[3], "R_var": np.nan if nan else m[4] / n}
    text = {"Q_mean": "mean of Q", "Q_var": "variance of Q", "R_mean": "mean of R",
            "R_var": "variance of R (Fig. 7)"}
    out = {k: xr.DataArray(v, attrs={"long_name": f"{text[k]} of the normalised VGT",
                                     "units": "1"}) for k, v in values.items()}
    out["count"] = xr.DataArray(np.int64(n), attrs={
        "long_name": "particles with finite Q and R", "units": "1"})
    return out


@dataclasses.dataclass
class PassResult:
    """What :func:`one_pass` gives back: the PDF file's Dataset and PDF (3D, else None),
    and the classes of the frame the figure shows (dims ``(particle,)``)."""

    pdf_dataset: xr.Dataset | None
    pdf: xr.DataArray | None
    shown_classes: xr.DataArray


def one_pass(ds, chain, classes_path, options):
    """Run the chain on every frame of ``ds`` once, writing ``classes_path`` as it goes.

    ``options``: ``source`` (the history, for messages), ``attrs`` (the classes file's
    global attributes), ``shown`` (the index of the figure's frame), ``progress`` (bool).
    Raises the no-usable-data error (before the caller renames the file) when no fluid
    particle has a finite ``Q`` in any frame.
    """
    n_time = ds.sizes["time"]
    kind = ds["kind"].values
    listed = listed_particles(kind)
    if listed.size == 0:
        raise no_usable_data(options["source"])
    three_d = int(ds.attrs["dimension"]) == 3
    names = ("P", "Q", "R", "Delta") if three_d else ("P", "Q", "Delta")
    sums = QRSums(chain.bins) if three_d else None
    usable, shown = False, None
    ids = ds["particle"].values
    with ClassesFile(classes_path, ids[listed], names, np.float32, options["attrs"]) as out, \
            progress_bar(n_time, "analyse", "frame", enabled=options["progress"]) as bar:
        for k in range(n_time):
            frame = ds.isel(time=slice(k, k + 1)).compute()
            inv = frame_invariants(frame, chain)
            if k == 0:
                for name in (*names, "flow_class"):
                    out.create(name, inv[name].attrs,
                               dtype=np.int8 if name == "flow_class" else None)
            out.append(float(frame["time"].values[0]),
                       {name: inv[name].values[0, listed] for name in (*names, "flow_class")})
            usable = usable or bool(np.isfinite(inv["Q"].values[0, listed]).any())
            if sums is not None:
                sums.add(inv["Q"].values[0, listed], inv["R"].values[0, listed])
            if k == options["shown"]:
                shown = inv["flow_class"].isel(time=0).assign_coords(particle=ids)
            bar.update(1)
    if not usable:
        raise no_usable_data(options["source"])
    pdf_ds, pdf = sums.dataset() if sums is not None else (None, None)
    return PassResult(pdf_ds, pdf, shown)
