"""Joint PDFs and moments of the normalised invariants in the Q-R plane (Figs. 4-7).

:func:`qr_pdf` is the empirical joint PDF of the invariants ``Q`` and ``R`` of the
normalised (eq. 29) velocity gradient tensor over particles (docs/method.md §4), one per
frame or one over a run; :func:`qr_moments` gives the mean and variance of ``Q`` and ``R``
over the same reduction (the variance of ``R`` is Fig. 7's quantity); :func:`delta_zero_curve`
is the ``Delta = 0`` curve drawn on Figs. 4-6 (``P = 0``: ``27 R^2 + 4 Q^3 = 0``).

Both reductions work on dask-backed data in bounded memory: the histogram is taken per
chunk (one task per chunk, counts of shape ``(n_Q, n_R)``) and the counts are summed by a
dask tree reduction, so no task ever holds more than one chunk of the invariants.

Bins: ``bins="auto"`` makes the bin count follow the sample count (:func:`auto_bins`:
``1.3 N^(1/4)`` per axis, clipped to [20, 100]), so that the isolines stay smooth for few
samples and resolve more for many; the range stays the fixed default below, so that runs
of the same size give the same edges and their counts can be pooled.

Default ranges (``range=None``), for a tensor of unit Frobenius norm (eq. 29), 3D:

* ``R = -det A``: ``|det A|`` is the product of the singular values, at most
  ``(|A|^2 / 3)^(3/2) = 3^(-3/2) = 0.19245`` (AM-GM), so ``R`` lies in [-0.2, 0.2];
* ``Q = ((tr S)^2 - |S|^2 + |W|^2) / 2`` with ``S``, ``W`` the symmetric and antisymmetric
  parts (``|S|^2 + |W|^2 = 1``, ``(tr S)^2 <= 3 |S|^2``): ``-1/2 <= Q <= 1``, the lower
  bound reached by traceless pure strain, the upper by isotropic expansion ``A = I/sqrt 3``
  (with ``compressible=False`` invariants, ``Q = -tr(A A)/2`` lies in [-1/2, 1/2]).

So the defaults are ``Q`` in [-0.5, 1.0] and ``R`` in [-0.2, 0.2]; no normalised tensor
falls outside them (checked on random tensors in ``tests/flowstruct_tests/eulerian/test_pdf.py``), and values beyond a
default bound by round-off (e.g. ``Q = -0.5000000000000001`` for pure strain) are counted in
the edge bin instead of being dropped.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import xarray as xr

from ..io.checks import check_bins
from .invariants import invariants
from ..gradients import normalise_vgt
from ..api import public

range_ = range  # the builtin, shadowed by qr_pdf's ``range`` argument

#: Default ranges of the normalised (eq. 29) 3D invariants (see the module docstring).
Q_RANGE = (-0.5, 1.0)
R_RANGE = (-0.2, 0.2)
#: Round-off allowed beyond a default bound (values there are put in the edge bin).
_ROUND_OFF = 1e-9
#: ``bins="auto"``: counts are taken on this many equal bins per axis in one pass, then
#: merged into :func:`auto_bins`' count, one of :data:`AUTO_BIN_COUNTS` (its divisors).
FINE_BINS = 600
AUTO_BIN_COUNTS = tuple(k for k in range_(20, 101) if FINE_BINS % k == 0)
#: :func:`auto_bins`: bins per axis ``AUTO_BINS_FACTOR * N^(1/4)``, clipped to [20, 100].
AUTO_BINS_FACTOR = 1.3
AUTO_BINS_RULE = ("bins per axis 1.3 N^(1/4) of the fewest samples N of a PDF, clipped to "
                  "[20, 100], the nearest divisor of 600 (flowstruct.eulerian.pdf.auto_bins)")


def _invariants_of(data):
    """The invariants Dataset of ``data``: a Dataset with ``Q``, ``R`` or a VGT DataArray."""
    if isinstance(data, xr.Dataset):
        inv = data
    elif isinstance(data, xr.DataArray) and {"i", "j"} <= set(data.dims):
        # A VGT: normalise it (eq. 29) unless normalise_vgt already did.
        A = data if "vgt_normalised" in data.coords else normalise_vgt(data)
        inv = invariants(A)
    else:
        raise TypeError("data must be an invariants Dataset (with Q and R) or a VGT "
                        "DataArray with dims (..., i, j)")
    if "Q" not in inv or "R" not in inv:
        raise ValueError("the Q-R plane needs 3D invariants (Q and R); a 2D VGT has no R")
    return inv


def _check_dims(inv, dims):
    dims = (dims,) if isinstance(dims, str) else tuple(dims)
    missing = [d for d in dims if d not in inv["Q"].dims]
    if missing:
        raise ValueError(f"dims {missing} not in the invariants' dims {inv['Q'].dims}")
    return dims


def _edges(bins, value_range, default, name, units):
    """Bin edges for one axis: ``bins`` an int or an array of edges."""
    if not isinstance(bins, (int, np.integer)):
        return np.asarray(bins, dtype=float), False
    if value_range is None:
        if units not in ("1", None):
            raise ValueError(f"{name} has units {units!r}, not a normalised (eq. 29) "
                             "invariant: give range explicitly")
        value_range, clip = default, True
    else:
        clip = False
    return np.linspace(value_range[0], value_range[1], int(bins) + 1), clip


def _bin_index(x, edges, clip):
    """Bin of each value, as np.histogram2d does (last edge inclusive); -1 outside."""
    if clip:
        # Only round-off can leave a default range (the bounds are exact): keep it in.
        x = np.where((x < edges[0]) & (x >= edges[0] - _ROUND_OFF), edges[0], x)
        x = np.where((x > edges[-1]) & (x <= edges[-1] + _ROUND_OFF), edges[-1], x)
    n = len(edges) - 1
    idx = np.searchsorted(edges, x, side="right") - 1
    idx[x == edges[-1]] = n - 1
    idx[(x < edges[0]) | (x > edges[-1])] = -1
    return idx


def _counts(q, r, q_edges, r_edges, q_clip, r_clip, n_reduced):
    """Histogram counts of one block, shape ``keep + (1,) * n_reduced + (nQ, nR)``."""
    nq, nr = len(q_edges) - 1, len(r_edges) - 1
    keep = q.shape[:q.ndim - n_reduced]
    qf = q.reshape(int(np.prod(keep, dtype=int)), -1)
    rf = r.reshape(qf.shape)
    out = np.zeros((qf.shape[0], nq * nr), dtype=np.int64)
    for k in range(qf.shape[0]):
        ok = np.isfinite(qf[k]) & np.isfinite(rf[k])  # NaN: zero tensor or non-fluid
        iq = _bin_index(qf[k][ok], q_edges, q_clip)
        ir = _bin_index(rf[k][ok], r_edges, r_clip)
        inside = (iq >= 0) & (ir >= 0)
        out[k] = np.bincount(iq[inside] * nr + ir[inside], minlength=nq * nr)
    return out.reshape(keep + (1,) * n_reduced + (nq, nr))


def auto_bins(n_samples):
    """Bins per axis of a Q-R histogram of ``n_samples`` samples (``bins="auto"``).

    The rule: ``1.3 N^(1/4)``, clipped to [20, 100] and rounded to the nearest (in ratio)
    of :data:`AUTO_BIN_COUNTS` (the divisors of :data:`FINE_BINS` in that interval, so that
    counts taken on the fine grid in one pass can be merged into it). The exponent is the
    MISE-optimal one of a 2D histogram (bin width ~ N^(-1/(d+2)), Scott 1979, 1992). The
    constant is set by the main job's PDF (3,600 fluid particles x 41 frames: 144,000
    samples, docs/method.md §4): at 25 bins per axis the lowest isoline of
    :func:`flowstruct.plot.plot_qr_pdf` (three decades below the peak: 14,508 samples in
    the peak bin) runs through bins of about ten samples and is smooth; at 40 bins (two
    to six samples) it is speckled, at 100 (one or two) it breaks up. 1M samples give 40
    bins, 10M 75, 35M and more 100.

    Parameters
    ----------
    n_samples : int
        The samples counted (finite Q and R in the range).

    Returns
    -------
    int
    """
    target = min(max(AUTO_BINS_FACTOR * float(max(n_samples, 0)) ** 0.25, 20.0), 100.0)
    return min(AUTO_BIN_COUNTS, key=lambda k: (abs(np.log(k / target)), k))


def is_auto(bins):
    """Whether ``bins`` asks for :func:`auto_bins` (the text ``"auto"``)."""
    return isinstance(bins, str) and bins == "auto"


# -- counts and moment partials, merged over frames and histories ------------------------

#: The moment partials of :func:`qr_partial`, in order: sample count, mean and sum of
#: squared deviations of ``Q``, then of ``R``.
MOMENT_FIELDS = ("n", "Q_mean", "Q_m2", "R_mean", "R_m2")


class QRBins(NamedTuple):
    """The Q-R histogram's edges, and whether samples outside a default range are clipped
    into the end bins; ``auto``: the fine grid of ``bins="auto"``, to be coarsened into
    :func:`auto_bins` (:func:`coarsen_counts`) once the samples are all counted."""

    q_edges: np.ndarray
    r_edges: np.ndarray
    q_clip: bool
    r_clip: bool
    auto: bool = False


def qr_bins(bins=100, range=None):
    """The :class:`QRBins` of ``bins`` (as :func:`qr_pdf` takes it: an int, ``(nQ, nR)``,
    ``(Q edges, R edges)`` or ``"auto"``) over ``range`` (``((qmin, qmax), (rmin,
    rmax))``; default :data:`Q_RANGE`, :data:`R_RANGE`, for normalised invariants)."""
    auto = is_auto(bins)
    if auto:
        bins = FINE_BINS
    qbins, rbins = (bins, bins) if isinstance(bins, (int, np.integer)) else bins
    qrange, rrange = (None, None) if range is None else range
    q_edges, q_clip = _edges(qbins, qrange, Q_RANGE, "Q", "1")
    r_edges, r_clip = _edges(rbins, rrange, R_RANGE, "R", "1")
    for name, e in (("Q", q_edges), ("R", r_edges)):
        if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0):
            raise ValueError(f"bins for {name}: need increasing edges (at least 2), got {e}")
    return QRBins(q_edges, r_edges, q_clip, r_clip, auto)


def qr_partial(q, r, bins):
    """The histogram counts and moment partials of samples ``q``, ``r`` (any shape, NaN
    where undefined: zero tensors, walls, absent particles), for merging with
    :func:`merge_partials`.

    Returns ``{"counts": (nQ, nR) int64, "moments": (5,) float64}``, the moments as
    :data:`MOMENT_FIELDS` (all zero without a finite sample).
    """
    q, r = np.asarray(q, np.float64).ravel(), np.asarray(r, np.float64).ravel()
    counts = _counts(q, r, bins.q_edges, bins.r_edges, bins.q_clip, bins.r_clip, 1)[0]
    ok = np.isfinite(q) & np.isfinite(r)
    q, r = q[ok], r[ok]
    moments = np.zeros(len(MOMENT_FIELDS))
    if q.size:
        qm, rm = q.mean(), r.mean()
        moments[:] = (q.size, qm, ((q - qm) ** 2).sum(), rm, ((r - rm) ** 2).sum())
    return {"counts": counts, "moments": moments}


def merge_partials(a, b):
    """Two partial reductions merged: counts (and any other entry, e.g. a frame count) add,
    the moments (``(5, ...)``, :data:`MOMENT_FIELDS` first) by Chan, Golub & LeVeque's
    pairwise update, so that merging in any order gives the moments of all the samples."""
    na, nb = a["moments"][0], b["moments"][0]
    n = na + nb
    safe = np.where(n > 0, n, 1.0)
    moments = np.empty_like(a["moments"])
    moments[0] = n
    for mean, m2 in ((1, 2), (3, 4)):
        delta = b["moments"][mean] - a["moments"][mean]
        moments[mean] = a["moments"][mean] + delta * nb / safe
        moments[m2] = a["moments"][m2] + b["moments"][m2] + delta * delta * na * nb / safe
    return {**{k: a[k] + b[k] for k in a if k != "moments"}, "moments": moments}


def _qr_arrays(inv, dims):
    """``Q`` and ``R`` as bare arrays, the kept dims first: ``(q, r, keep)``."""
    q, r = xr.broadcast(inv["Q"], inv["R"])
    q = q.reset_coords(drop=True)
    r = r.reset_coords(drop=True)
    keep = [d for d in q.dims if d not in dims]
    return q.transpose(*keep, *dims), r.transpose(*keep, *dims), keep


def _histogram(q, r, keep, edges):
    """Counts of shape ``keep + (nQ, nR)`` (dask-backed if the data are), summed over the
    reduced dims. ``edges``: ``(q_edges, r_edges, q_clip, r_clip)``."""
    import dask.array as dsa

    q_edges, r_edges = edges[0], edges[1]
    nq, nr, nk = len(q_edges) - 1, len(r_edges) - 1, len(keep)
    n_red = q.ndim - nk
    args = (*edges, n_red)
    qd, rd = q.data, r.data
    if not (isinstance(qd, dsa.Array) or isinstance(rd, dsa.Array)):
        return _counts(np.asarray(qd), np.asarray(rd), *args).sum(
            axis=tuple(range_(nk, nk + n_red)))
    qd = dsa.asarray(qd)
    rd = dsa.asarray(rd).rechunk(qd.chunks)
    # One task per chunk, counts (keep chunk, 1 per reduced block, nQ, nR); then a
    # tree-reduced sum over the block axes: memory is bounded by a chunk.
    chunks = (qd.chunks[:nk] + tuple((1,) * len(c) for c in qd.chunks[nk:])
              + ((nq,), (nr,)))
    blocks = dsa.map_blocks(_counts, qd, rd, *args, dtype=np.int64, chunks=chunks,
                            new_axis=[qd.ndim, qd.ndim + 1])
    return blocks.sum(axis=tuple(range_(nk, nk + n_red)))


def coarsen_counts(counts, q_edges, r_edges, bins):
    """Counts on :data:`FINE_BINS` equal bins per axis merged into ``bins`` per axis.

    ``bins`` divides :data:`FINE_BINS`; the coarse edges are every ``FINE_BINS // bins``-th
    fine edge, so the merged counts are exactly those of a histogram on the coarse edges.
    Returns ``(counts, q_edges, r_edges)``; ``counts`` has shape ``(..., nQ, nR)``.
    """
    counts = np.asarray(counts)
    if counts.shape[-2:] != (FINE_BINS, FINE_BINS) or FINE_BINS % int(bins):
        raise ValueError(f"coarsen_counts: counts of shape (..., {FINE_BINS}, {FINE_BINS}) "
                         f"into a divisor of {FINE_BINS}, got {counts.shape} into {bins}")
    step = FINE_BINS // int(bins)
    shape = counts.shape[:-2] + (int(bins), step, int(bins), step)
    return (counts.reshape(shape).sum(axis=(-3, -1)), np.asarray(q_edges)[::step],
            np.asarray(r_edges)[::step])


def _fewest_samples(counts):
    """The smallest positive sample count over the kept dims (0 if none): the sample count
    that ``bins="auto"`` serves, so that every kept PDF (every frame's) is smooth."""
    n = np.asarray(counts).sum(axis=(-2, -1)).ravel()
    n = n[n > 0]
    return int(n.min()) if n.size else 0


@public(accessor="tensor")
def qr_pdf(data, bins=100, dims=("particle",), range=None, density=True):
    """Empirical joint PDF of the normalised invariants in the Q-R plane (Figs. 4-6).

    docs/method.md §4: the PDF over particles of ``(R, Q)`` of the normalised (eq. 29)
    VGT, NaN particles excluded (zero tensors flagged by ``normalise_vgt``, non-fluid and
    absent particles). ``dims=("particle",)`` gives one PDF per frame, ``("time",
    "particle")`` one over the run; the other dims are kept. On dask-backed data each chunk
    is histogrammed by its own task and the counts are summed (bounded memory).

    Parameters
    ----------
    data : xarray.Dataset or xarray.DataArray
        An invariants Dataset with ``Q`` and ``R`` (:func:`flowstruct.invariants` of a
        normalised 3D VGT), or a VGT DataArray with dims ``(..., i, j)``: then
        ``invariants(normalise_vgt(A))`` is computed first (compressible forms; a tensor
        already carrying the ``vgt_normalised`` coordinate is not normalised again).
    bins : int, (int, int), (array, array) or "auto", default 100
        Bins along ``Q`` and ``R`` (as for ``np.histogram2d``, but in the order Q, R): a
        number of equal bins over ``range`` or explicit bin edges; at most
        ``solver.core.limits.MAX_BINS`` bins per axis (a ValueError before any work).
        ``"auto"``: the bin count follows the sample count (:func:`auto_bins`, of the
        fewest samples of a kept PDF), found in the same pass: the counts are taken on
        :data:`FINE_BINS` bins per axis and merged. The result is then computed (its
        shape depends on the data), not lazy.
    dims : str or sequence of str, default ("particle",)
        Dims reduced over.
    range : ((float, float), (float, float)), optional
        ``((Q_min, Q_max), (R_min, R_max))``. Default ``Q_RANGE = (-0.5, 1.0)``,
        ``R_RANGE = (-0.2, 0.2)``, which hold every normalised 3D tensor (module
        docstring); required when the invariants are not normalised (units other than "1").
        Samples outside an explicit range are dropped, as by ``np.histogram2d``.
    density : bool, default True
        Divide the counts by the number of samples in range and by the bin area, so that
        ``pdf.sum(("Q", "R")) * dQ * dR == 1`` (``np.histogram2d(density=True)``).

    Returns
    -------
    xarray.DataArray
        ``qr_pdf`` with dims ``(..., "Q", "R")`` (the kept dims of the invariants first,
        ``Q`` the rows, so ``ax.contour(pdf.R, pdf.Q, pdf)`` draws the paper's axes), bin
        centre coordinates ``Q`` and ``R``, the coordinate ``n_samples`` (kept dims: samples
        in range) and attributes ``Q_edges``, ``R_edges`` (and ``bins_rule`` for "auto").
        All-NaN frames give NaN with ``density=True``.
    """
    inv = _invariants_of(data)
    dims = _check_dims(inv, dims)
    q, r, keep = _qr_arrays(inv, dims)
    auto = is_auto(bins)
    if not auto:
        check_bins(bins)
    qbins, rbins = ((FINE_BINS, FINE_BINS) if auto else (bins, bins)
                    if isinstance(bins, (int, np.integer)) else bins)
    qrange, rrange = (None, None) if range is None else range
    q_edges, q_clip = _edges(qbins, qrange, Q_RANGE, "Q", inv["Q"].attrs.get("units"))
    r_edges, r_clip = _edges(rbins, rrange, R_RANGE, "R", inv["R"].attrs.get("units"))
    counts = _histogram(q, r, keep, (q_edges, r_edges, q_clip, r_clip))
    if auto:
        import dask

        (counts,) = dask.compute(counts)
        counts, q_edges, r_edges = coarsen_counts(counts, q_edges, r_edges,
                                                  auto_bins(_fewest_samples(counts)))
    out = xr.DataArray(counts, dims=(*keep, "Q", "R"),
                       coords={d: q.coords[d] for d in keep if d in q.coords})
    out = pdf_from_counts(out, q_edges, r_edges, density)
    out.attrs["reduced_dims"] = " ".join(dims)
    if auto:
        out.attrs["bins_rule"] = AUTO_BINS_RULE
    return out


def pdf_from_counts(counts, q_edges, r_edges, density=True):
    """The ``qr_pdf`` DataArray (:func:`qr_pdf`'s Returns) of histogram ``counts`` with
    dims ``(..., "Q", "R")`` on the bins ``q_edges``, ``r_edges``."""
    n = counts.sum(("Q", "R"))
    out = counts
    if density:
        area = np.outer(np.diff(q_edges), np.diff(r_edges))
        out = counts / (n.where(n > 0) * xr.DataArray(area, dims=("Q", "R")))
    out = out.assign_coords(Q=0.5 * (q_edges[1:] + q_edges[:-1]),
                            R=0.5 * (r_edges[1:] + r_edges[:-1]), n_samples=n)
    out.coords["Q"].attrs = {"long_name": "second invariant Q of the normalised VGT "
                             "(bin centre)", "units": "1"}
    out.coords["R"].attrs = {"long_name": "third invariant R of the normalised VGT "
                             "(bin centre)", "units": "1"}
    out.coords["n_samples"].attrs = {"long_name": "particles in the histogram range",
                                     "units": "1"}
    out.name = "qr_pdf"
    out.attrs = {
        "long_name": ("joint PDF of the normalised invariants Q, R (Figs. 4-6)" if density
                      else "joint histogram counts of the normalised invariants Q, R"),
        "units": "1",
        "Q_edges": np.asarray(q_edges),
        "R_edges": np.asarray(r_edges),
    }
    return out


@public(accessor="tensor")
def qr_moments(data, dims=("particle",)):
    """Mean and variance of the normalised invariants Q and R (Fig. 7: variance of R).

    NaN particles are excluded (``skipna``), as in :func:`qr_pdf`; variances are the
    population variances (``ddof=0``, ``np.nanvar``). Lazy on dask-backed data (dask's
    tree reductions).

    Parameters
    ----------
    data : xarray.Dataset or xarray.DataArray
        As for :func:`qr_pdf`.
    dims : str or sequence of str, default ("particle",)
        Dims reduced over (``("time", "particle")`` for one value per run).

    Returns
    -------
    xarray.Dataset
        ``Q_mean``, ``Q_var``, ``R_mean``, ``R_var`` and ``count`` (the non-NaN samples)
        with the kept dims.
    """
    inv = _invariants_of(data)
    dims = _check_dims(inv, dims)
    q, r = (inv[v].reset_coords(drop=True) for v in ("Q", "R"))
    ok = q.notnull() & r.notnull()  # the same samples for both, as in the PDF
    q, r = q.where(ok), r.where(ok)
    out = xr.Dataset({
        "Q_mean": q.mean(dims, skipna=True),
        "Q_var": q.var(dims, skipna=True),
        "R_mean": r.mean(dims, skipna=True),
        "R_var": r.var(dims, skipna=True),
        "count": ok.sum(dims),
    })
    for v, text in (("Q_mean", "mean of Q"), ("Q_var", "variance of Q"),
                    ("R_mean", "mean of R"), ("R_var", "variance of R (Fig. 7)")):
        out[v].attrs = {"long_name": f"{text} of the normalised VGT", "units": "1"}
    out["count"].attrs = {"long_name": "particles with finite Q and R"}
    out.attrs = {"reduced_dims": " ".join(dims)}
    return out


@public
def delta_zero_curve(R=201):
    """The ``Delta = 0`` curve of the Q-R plane for ``P = 0`` (Figs. 4-6, eq. 14).

    ``(Q/3)^3 + (R/2)^2 = 0``, i.e. ``27 R^2 + 4 Q^3 = 0``: ``Q = -(27 R^2 / 4)^(1/3)``.
    Above it (``Delta > 0``) the eigenvalues are a complex pair (focus), below it real.

    Parameters
    ----------
    R : int or array_like, default 201
        Values of ``R``, or a number of points spread over ``R_RANGE``.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``R`` and ``Q`` on the curve.
    """
    if np.ndim(R) == 0 and isinstance(R, (int, np.integer)):
        R = np.linspace(R_RANGE[0], R_RANGE[1], int(R))
    R = np.asarray(R, dtype=float)
    return R, -np.cbrt(27.0 * R * R / 4.0)
