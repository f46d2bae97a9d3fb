"""Lagrangian measures of a particle history: pairs, relative dispersion, pair FTLE, and the
averaged invariants of a marked group (seed paper section IV, ``docs/method.md`` §5).

* :func:`make_pairs` couples initially nearby particles, reproducibly (rule below), or each
  tracer with its parent;
* :func:`pair_separation`, :func:`relative_dispersion` (eq. 30) and :func:`pair_ftle`
  (eq. 31) follow the couples in time;
* :func:`group_vgt` and :func:`group_invariants`: the VGT and the mean and spread of its
  invariants over a marked group, frame by frame (Figs. 12 and 14): fluid particles use
  :func:`flowstruct.velocity_gradient` (optionally smoothed, eq. 28), tracers
  :func:`flowstruct.velocity_gradient_at` at their own positions from the fluid particles.

Pairing rule (``couple="nearest"``)
    At the reference frame (``time``, or the first frame in which every chosen particle
    exists), the chosen particles are visited in ascending id; each one not yet paired is
    coupled with its nearest not-yet-paired chosen particle (distance by minimum image on
    periodic axes; ties broken by the smaller id) within ``radius``; a particle with no
    such partner stays single. ``N`` particles give ``N/2`` couples when no radius stops
    them (one single left over when ``N`` is odd). The result depends only on the
    positions at the reference frame and the ids, never on the storage order.

What the paper leaves unclear (decided here)
    * Eq. 30 is printed ``D(t; t0, d0)^2 = 1/(N/2) sum_{a=1,3,5,...} |x_a - x_{a+1}|^2``
      while the sentence before it says "paired to form N couples": with the sum over every
      other particle, ``N`` is the number of *particles* and there are ``N/2`` couples
      (``docs/method.md`` §5), so ``D^2`` is the mean square separation over the couples.
      It is the separation itself, not its change ``|d - d0|`` used by some authors; ``t0``
      and ``d0`` only say that the couples were formed at ``t0`` with separations ``d0``.
    * Eq. 31, ``Lambda(t) = log(d(t)/d0)/t``: ``log`` is the natural logarithm and ``t``
      "the elapsed time", ``t - t0``. It is a two-particle, finite-separation estimate:
      it equals the FTLE of :mod:`flowstruct.lagrangian.ftle` only for a couple aligned with the
      most stretching direction, or as ``t`` grows. For a tracer born on its parent ``d0 = 0``
      exactly and eq. 31 is undefined; :func:`pair_ftle` then measures from the first
      later frame with ``d > 0``. That tiny ``d0`` is the paper's "artificially large early
      FTLE" of mixed couples (Fig. 11), which the result reproduces rather than hides.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from solver.core import schema

from .ftle import nearest_frame_index
from ..gradients.interpolate import velocity_gradient_at
from ..eulerian.invariants import invariants
from ..gradients.periodic import minimum_image as _minimum_image
from ..gradients.periodic import periodic_box, periodic_tree
from ..gradients import normalise_vgt, smooth_vgt, velocity_gradient
from ..api import public

COUPLES = ("nearest", "parent")
_PAIR = "pair"


# -- helpers -------------------------------------------------------------------------------------


def _ids(ds, particles, name="particles"):
    """Particle ids from ids, a boolean mask over ``particle``, or a DataArray of either."""
    all_ids = np.asarray(ds[schema.PARTICLE_DIM].values)
    if isinstance(particles, xr.DataArray):
        if particles.dtype == bool and schema.PARTICLE_DIM in particles.dims:
            return np.asarray(particles[schema.PARTICLE_DIM].values[particles.values])
        particles = particles.values
    values = np.asarray(particles)
    if values.dtype == bool:
        if values.shape != all_ids.shape:
            raise ValueError(f"{name}: a boolean mask must have one entry per particle "
                             f"({all_ids.size}), got shape {values.shape}")
        return all_ids[values]
    values = np.unique(values.astype(np.int64).reshape(-1))
    missing = np.setdiff1d(values, all_ids)
    if missing.size:
        raise ValueError(f"{name}: particle id(s) {missing[:10].tolist()} are not in the "
                         f"Dataset's 'particle' coordinate")
    return values


def _period(ds, d):
    """Per-axis period (0: not periodic) from the Dataset's attributes."""
    return periodic_box(ds.attrs, d).period


def _reference_frame(ds, ids, time):
    """Index of the reference frame: nearest to ``time``, else the first with all ``ids``."""
    if time is not None:
        return nearest_frame_index(ds, time, what="make_pairs: time")
    pos = ds["position"].sel({schema.PARTICLE_DIM: ids})
    exists = np.isfinite(pos).all(schema.SPACE_DIM).all(schema.PARTICLE_DIM).values
    frames = np.flatnonzero(exists)
    if frames.size == 0:
        raise ValueError("make_pairs: no frame holds every chosen particle; give time=")
    return int(frames[0])


def _kind_names(kinds):
    names = dict(enumerate(schema.KIND_NAMES))
    return [names.get(int(k), str(int(k))) for k in kinds]


# -- pairs ---------------------------------------------------------------------------------------


@public(accessor="dataset")
def make_pairs(ds, particles=None, *, couple="nearest", radius=None, time=None):
    """Couple initially nearby particles (or each tracer with its parent) for eqs. 30-31.

    Parameters
    ----------
    ds : xarray.Dataset
        A particle history (``open_history``/``from_arrays`` layout).
    particles : array_like of int, boolean mask, or DataArray, optional
        The particles to pair (ids). Default: every fluid particle for ``"nearest"``,
        every particle with a parent for ``"parent"``.
    couple : {"nearest", "parent"}
        ``"nearest"``: the greedy nearest-neighbour rule of the module docstring (SPH-SPH
        couples from fluid ids, tracer-tracer couples from tracer ids). ``"parent"``: each
        chosen particle with a parent (``parent != -1``) is coupled with it (``first`` is
        the parent, ``second`` the child): the paper's mixed SPH-tracer couples.
    radius : float, optional
        ``"nearest"`` only: largest initial separation of a couple [m] (default none).
    time : float, optional
        Reference time (nearest frame); default the first frame in which every chosen
        particle (and, for ``"parent"``, every parent) exists.

    Returns
    -------
    xarray.Dataset
        Over dim ``pair``: ``first``, ``second`` (particle ids, int64), ``couple`` (str:
        ``"fluid-fluid"``, ``"tracer-tracer"``, ..., or ``"parent-child"``),
        ``initial_separation`` [m]. Attrs: ``time`` (the reference frame's time, s),
        ``couple``, ``rule``, ``radius``.
    """
    if couple not in COUPLES:
        raise ValueError(f"make_pairs: couple must be one of {COUPLES}, got {couple!r}")
    for name in ("position", "kind"):
        if name not in ds.variables:
            raise ValueError(f"make_pairs: the Dataset has no {name!r} (see data_schema.md)")
    period = _period(ds, ds.sizes[schema.SPACE_DIM])
    if couple == "parent":
        first, second, k, labels, rule = _parent_couples(ds, particles, time)
    else:
        first, second, k, labels, rule = _nearest_couples(ds, particles, time, period, radius)
    frame = ds["position"].isel(time=k)
    x1 = np.asarray(frame.sel({schema.PARTICLE_DIM: first}).values, dtype=np.float64)
    x2 = np.asarray(frame.sel({schema.PARTICLE_DIM: second}).values, dtype=np.float64)
    d0 = np.sqrt((_minimum_image(x2 - x1, period) ** 2).sum(axis=1))
    t_ref = float(ds["time"].values[k])
    return xr.Dataset(
        {
            "first": (_PAIR, first.astype(np.int64), {"long_name": "particle id of the "
                                                              "couple's first member"}),
            "second": (_PAIR, second.astype(np.int64), {"long_name": "particle id of the "
                                                                "couple's second member"}),
            "couple": (_PAIR, labels.astype(str), {"long_name": "kinds of the couple"}),
            "initial_separation": (_PAIR, d0, {"units": "m", "long_name":
                                               "separation at the reference time (d0)"}),
        },
        coords={_PAIR: np.arange(first.size)},
        attrs={"time": t_ref, "couple": couple, "rule": rule,
               "radius": float("inf") if radius is None else float(radius)},
    )


def _parent_couples(ds, particles, time):
    """``couple="parent"``: (first = parents, second = children, reference frame, labels,
    rule) of the chosen particles that have a parent."""
    if "parent" not in ds.variables:
        raise ValueError("make_pairs(couple='parent'): the Dataset has no 'parent' "
                         "variable (a history whose writer was given parents)")
    parent_of = ds["parent"].to_series()
    if particles is None:
        children = np.asarray(parent_of.index[parent_of.values != schema.NO_PARENT])
    else:
        children = _ids(ds, particles)
        children = children[parent_of.loc[children].values != schema.NO_PARENT]
    parents = parent_of.loc[children].values.astype(np.int64)
    unknown = np.setdiff1d(parents, np.asarray(ds[schema.PARTICLE_DIM].values))
    if unknown.size:
        raise ValueError(f"make_pairs: parent id(s) {unknown[:10].tolist()} of the "
                         f"chosen tracers are not particles of the Dataset")
    first, second = parents, np.asarray(children, dtype=np.int64)
    if first.size == 0:
        raise ValueError("make_pairs(couple='parent'): none of the chosen particles has "
                         "a parent")
    k = _reference_frame(ds, np.union1d(first, second), time)
    labels = np.full(first.size, "parent-child", dtype=object)
    rule = "each chosen particle with a parent, coupled with its parent (first = parent)"
    return first, second, k, labels, rule


def _nearest_couples(ds, particles, time, period, radius):
    """``couple="nearest"``: (first, second, reference frame, labels, rule) by the greedy
    rule of the module docstring, labelled by the kinds of the two members."""
    kind_of = ds["kind"].to_series()
    ids = (np.asarray(kind_of.index[kind_of.values == schema.KIND_FLUID])
           if particles is None else _ids(ds, particles))
    if ids.size < 2:
        raise ValueError(f"make_pairs: need at least 2 particles to pair, got {ids.size}")
    k = _reference_frame(ds, ids, time)
    x = np.asarray(ds["position"].isel(time=k).sel({schema.PARTICLE_DIM: ids}).values,
                   dtype=np.float64)
    present = np.all(np.isfinite(x), axis=1)
    first, second = _greedy_nearest(ids[present], x[present], period, radius)
    kinds = np.sort(np.stack([kind_of.loc[first].values, kind_of.loc[second].values]),
                    axis=0)  # (2, pair), smaller kind code first
    low, high = _kind_names(kinds[0]), _kind_names(kinds[1])
    labels = np.array([f"{a}-{b}" for a, b in zip(low, high)], dtype=object)
    rule = ("ascending id; each unpaired particle coupled with its nearest unpaired "
            "particle at the reference frame (minimum image; ties: smaller id)"
            + ("" if radius is None else f" within {float(radius)} m"))
    return first, second, k, labels, rule


def _greedy_nearest(ids, x, period, radius):
    """The pairing rule: ascending id, nearest unpaired partner (see the module docstring)."""
    order = np.argsort(ids, kind="stable")
    ids, x = ids[order], x[order]
    n = ids.size
    periodic = periodic_tree(x, period)
    tree, index, query = periodic.tree, periodic.index, periodic.wrap(x)
    bound = np.inf if radius is None else float(radius)
    paired = np.zeros(n, dtype=bool)
    first, second = [], []
    k = min(n, 16)
    dist, idx = tree.query(query, k=k, distance_upper_bound=bound)
    dist, idx = np.atleast_2d(dist), np.atleast_2d(idx)
    for a in range(n):
        if paired[a]:
            continue
        partner = _first_unpaired(a, dist[a], idx[a], paired, n, index)
        if partner is None and k < n and np.isfinite(dist[a, -1]):
            # All k nearest already taken: look further (rare; a full query for this one).
            da, ia = tree.query(query[a], k=n, distance_upper_bound=bound)
            partner = _first_unpaired(a, np.atleast_1d(da), np.atleast_1d(ia), paired, n, index)
        if partner is None:
            continue
        paired[a] = paired[partner] = True
        first.append(ids[a])
        second.append(ids[partner])
    return np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)


def _first_unpaired(a, dist, idx, paired, n, index):
    """Nearest unpaired candidate; among equal distances the smallest id (= smallest index,
    the points being sorted by id)."""
    best, best_d = None, np.inf
    for dd, ii in zip(dist, idx):
        if ii >= n or not np.isfinite(dd):
            break
        b = int(index[ii])
        if b == a or paired[b]:
            continue
        if dd < best_d or (dd == best_d and b < best):
            best, best_d = b, dd
        elif dd > best_d:
            break
    return best


# -- dispersion and pair FTLE ---------------------------------------------------------------------


def _check_pairs(ds, pairs):
    for name in ("first", "second"):
        if name not in pairs.variables:
            raise ValueError(f"pairs has no {name!r}: build it with make_pairs")
    if "time" not in pairs.attrs:
        raise ValueError("pairs has no 'time' attribute (the reference time): use make_pairs")
    if "time" not in ds.dims:
        raise ValueError("the Dataset needs a 'time' dimension (several frames)")


@public
def pair_separation(ds, pairs):
    """Separation ``d(t) = |x_first - x_second|`` of every couple (minimum image on periodic
    axes), over the Dataset's frames; NaN before the pairs' reference time and where either
    particle is absent.

    Returns
    -------
    xarray.DataArray
        ``pair_separation`` (time, pair) [m], with the coordinate ``elapsed`` (time,) [s],
        the time since the reference time.
    """
    _check_pairs(ds, pairs)
    pdim = schema.PARTICLE_DIM
    d = ds.sizes[schema.SPACE_DIM]
    period = _period(ds, d)
    x1 = ds["position"].sel({pdim: pairs["first"].values})
    x2 = ds["position"].sel({pdim: pairs["second"].values})
    delta = np.asarray(x2.values, dtype=np.float64) - np.asarray(x1.values, dtype=np.float64)
    sep = np.sqrt((_minimum_image(delta, period) ** 2).sum(axis=-1))  # (time, pair)
    times = np.asarray(ds["time"].values, dtype=np.float64)
    t_ref = float(pairs.attrs["time"])
    # A frame a hair before the reference (float round-off of the time) still counts.
    before = times < t_ref - 1e-9 * max(1.0, abs(t_ref))
    sep[before] = np.nan
    return xr.DataArray(
        sep, dims=("time", _PAIR), name="pair_separation",
        coords={"time": ds["time"].values, _PAIR: pairs[_PAIR].values,
                "elapsed": ("time", times - t_ref, {"units": "s",
                                                    "long_name": "time since pairing"})},
        attrs={"units": "m", "long_name": "separation of the couple"},
    )


@public(accessor="dataset")
def relative_dispersion(ds, pairs, squared=False):
    """Relative dispersion of the couples, eq. 30: ``D(t)^2 = mean over couples of d(t)^2``.

    The mean is over the couples whose members both exist in the frame (the number is the
    coordinate ``pairs_counted``). See the module docstring for the paper's ``N`` vs ``N/2``.

    Returns
    -------
    xarray.DataArray
        ``relative_dispersion`` (time,): ``D`` [m] (``D^2`` [m2] with ``squared=True``),
        NaN before the reference time; coordinates ``elapsed`` and ``pairs_counted``.
    """
    sep = pair_separation(ds, pairs)
    sq = sep ** 2
    counted = np.isfinite(sep).sum(_PAIR)
    d2 = sq.sum(_PAIR, skipna=True) / counted.where(counted > 0)
    out = d2 if squared else np.sqrt(d2)
    out = out.assign_coords(pairs_counted=counted)
    out.name = "relative_dispersion"
    out.attrs = {"units": "m2" if squared else "m",
                 "long_name": "relative dispersion of the couples (eq. 30)"
                 + (", squared" if squared else ""),
                 "couples": int(pairs.sizes[_PAIR]), "reference_time": float(pairs.attrs["time"])}
    return out


@public(accessor="dataset")
def pair_ftle(ds, pairs):
    """Finite-time Lyapunov exponent of each couple, eq. 31: ``ln(d(t)/d0) / (t - t0)``.

    ``t0`` is the pairs' reference time and ``d0`` the separation then; for a couple with
    ``d0 = 0`` (a tracer born exactly on its parent) the first later frame with ``d > 0``
    is its reference instead (coordinate ``reference_time``). NaN at and before the
    reference and where either particle is absent. Average over ``pair`` for the paper's
    curves (Figs. 11, 15).

    Returns
    -------
    xarray.DataArray
        ``pair_ftle`` (time, pair) [s-1]; coordinates ``elapsed`` (time since the pairs'
        reference time) and ``reference_time`` (pair).
    """
    sep = pair_separation(ds, pairs)
    values = sep.values
    times = np.asarray(ds["time"].values, dtype=np.float64)
    _n_time, n_pair = values.shape
    with np.errstate(invalid="ignore"):
        positive = np.isfinite(values) & (values > 0)
    has = positive.any(axis=0)
    first = np.where(has, positive.argmax(axis=0), 0)
    cols = np.arange(n_pair)
    d_ref = np.where(has, values[first, cols], np.nan)
    t_ref = np.where(has, times[first], np.nan)
    elapsed = times[:, None] - t_ref[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.log(values / d_ref[None, :]) / elapsed
    lam[~(elapsed > 0)] = np.nan
    return xr.DataArray(
        lam, dims=("time", _PAIR), name="pair_ftle",
        coords={"time": sep["time"].values, _PAIR: sep[_PAIR].values,
                "elapsed": sep["elapsed"],
                "reference_time": (_PAIR, t_ref, {"units": "s", "long_name":
                                                  "time of d0 for the couple"})},
        attrs={"units": "s-1", "long_name": "finite-time Lyapunov exponent of the couple "
                                            "(eq. 31)"},
    )


# -- invariants of a marked group -----------------------------------------------------------------


@public
def group_vgt(ds, particles, *, method="corrected", eps_A=None, iterations=1,
              include_boundary=True):
    """VGT of every member of a marked group, frame by frame.

    Fluid members: :func:`flowstruct.velocity_gradient` (``method``, ``include_boundary``),
    smoothed by eq. 28 when ``eps_A`` is given. Tracer members:
    :func:`flowstruct.velocity_gradient_at` at their positions from the fluid particles
    (``method``; not smoothed: eq. 28 is a sum over particles, which tracers are not).

    Returns
    -------
    xarray.DataArray
        ``velocity_gradient`` (time, particle, i, j) [s-1] over the group's ids (fluid
        first, then tracers, each in ascending id); NaN where a member is absent.
    """
    ids = _ids(ds, particles)
    kind = ds["kind"].sel({schema.PARTICLE_DIM: ids}).values
    bad = ids[(kind != schema.KIND_FLUID) & (kind != schema.KIND_TRACER)]
    if bad.size:
        raise ValueError(f"group_vgt: particle(s) {bad[:10].tolist()} are neither fluid nor "
                         f"tracer; a group's invariants need one of those kinds")
    fluid = ids[kind == schema.KIND_FLUID]
    tracer = ids[kind == schema.KIND_TRACER]
    parts = []
    if fluid.size:
        A = velocity_gradient(ds, method=method, include_boundary=include_boundary)
        if eps_A is not None:
            A = smooth_vgt(A, ds, eps_A, iterations=iterations)
        parts.append(A.sel({schema.PARTICLE_DIM: fluid}).reset_coords(drop=True))
    if tracer.size:
        frames = []
        for k in range(ds.sizes["time"]):
            frame = ds.isel(time=k)
            points = np.asarray(frame["position"].sel({schema.PARTICLE_DIM: tracer}).values,
                                dtype=np.float64)
            at = velocity_gradient_at(points, frame, method=method,
                                      include_boundary=False)
            frames.append(at["velocity_gradient"].values)
        labels = ds[schema.SPACE_DIM].values
        parts.append(xr.DataArray(
            np.stack(frames), dims=("time", schema.PARTICLE_DIM, "i", "j"),
            coords={"time": ds["time"].values, schema.PARTICLE_DIM: tracer, "i": labels,
                    "j": labels},
            attrs={"units": "s-1", "method": method}))
    if not parts:
        raise ValueError("group_vgt: the group is empty")
    out = xr.concat(parts, dim=schema.PARTICLE_DIM) if len(parts) > 1 else parts[0]
    out.name = "velocity_gradient"
    out.attrs = {"units": "s-1", "method": method,
                 "long_name": "velocity gradient tensor of the group's members"}
    return out


@public(accessor="dataset")
def group_invariants(ds, particles, *, method="corrected", eps_A=None, iterations=1,
                     normalise=False, compressible=True, include_boundary=True):
    """Time series of the group-averaged invariants (Figs. 12 and 14).

    The invariants (:func:`flowstruct.invariants`) of :func:`group_vgt` (normalised by
    eq. 29 when ``normalise``), averaged over the members present in each frame.

    Returns
    -------
    xarray.Dataset
        Over ``time``: for each invariant ``X`` (``P``, ``Q``[, ``R``], ``Delta``) the mean
        ``X`` and the standard deviation ``X_std`` (ddof 0) over the group, and ``count``
        (members with a finite tensor in the frame).
    """
    A = group_vgt(ds, particles, method=method, eps_A=eps_A, iterations=iterations,
                  include_boundary=include_boundary)
    if normalise:
        A = normalise_vgt(A)
    inv = invariants(A, compressible=compressible)
    p = schema.PARTICLE_DIM
    out = {}
    for name, var in inv.data_vars.items():
        if p not in var.dims:
            continue
        mean = var.mean(p, skipna=True)
        mean.attrs = dict(var.attrs, long_name=f"group mean of {name}")
        std = var.std(p, skipna=True)
        std.attrs = dict(var.attrs, long_name=f"group standard deviation of {name}")
        out[name] = mean
        out[f"{name}_std"] = std
    finite = np.isfinite(A).all(("i", "j")).sum(p)
    out["count"] = finite.assign_attrs(long_name="group members with a finite VGT")
    res = xr.Dataset(out).reset_coords(drop=True)
    res.attrs = {"method": method, "normalised": int(bool(normalise)),
                 "eps_A": float("nan") if eps_A is None else float(eps_A),
                 "members": int(A.sizes[p])}
    return res
