"""Lagrangian-averaged vorticity deviation (LAVD) and rotationally coherent eddies.

Haller, G., Hadjighasem, A., Farazmand, M. & Huhn, F. (2016). Defining coherent vortices
objectively from the vorticity. J. Fluid Mech. 795, 136-173.

``LAVD_t0^t1(x0) = int_t0^t1 |omega(x(t), t) - <omega>(t)| dt`` (their definition: the
trajectory integral, without the 1 / (t1 - t0) some later codes put in front; numbacs has
none either), along the trajectory ``x(t)`` of the
particle at ``x0``; ``<omega>(t)`` is the spatial mean of the vorticity over the fluid at
time t. SPH particles *are* the trajectories, so no advection is needed: each frame's
vorticity comes from the particles' own VGT (:func:`flowstruct.velocity_gradient`), the
mean is weighted by the particles' volumes ``m / rho`` (the SPH quadrature), and the time
integral is the trapezoid rule over the frames between t0 and t1 (``docs/method.md §7``).
In 3D ``|.|`` is the norm of the vector deviation.

Rotationally coherent vortices (Haller et al. 2016, section 5): in 2D, a vortex boundary is
the outermost closed, nearly convex level curve of the LAVD field at t0 around a local
maximum (the vortex centre) containing no other maximum; nearly convex means a convexity
deficiency ``(area of convex hull - area) / area`` below a bound. :func:`lavd_eddies`
interpolates the particles' LAVD onto a grid at their t0 positions
(:func:`scipy.interpolate.griddata`) and takes the level curves from ``contourpy``. In 3D
it returns the LAVD maxima, the vortex cores.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import ndimage
from scipy.interpolate import griddata
from scipy.spatial import ConvexHull, cKDTree

from ..eulerian.criteria import vorticity
from .time_window import frame_index
from ..gradients import smooth_vgt, velocity_gradient
from ..api import public


def _frame_range(ds, t0, t1):
    i0 = frame_index(ds, t0, what="lavd: t0")
    i1 = frame_index(ds, t1, what="lavd: t1")
    if i0 == i1:
        raise ValueError(f"lavd: t0 = {t0} and t1 = {t1} select the same frame; the "
                         "interval needs at least two frames")
    step = 1 if i1 > i0 else -1
    return list(range(i0, i1 + step, step))


def _deviation(frame, method, eps_A):
    """|omega - <omega>| of every particle in one frame (NaN where there is no VGT)."""
    A = velocity_gradient(frame, method=method)
    if eps_A:
        A = smooth_vgt(A, frame, eps_A)
    omega = np.asarray(vorticity(A).values, dtype=np.float64)
    omega = omega[:, None] if omega.ndim == 1 else omega
    volume = np.asarray(frame.mass.values / frame.density.values, dtype=np.float64)
    ok = np.isfinite(omega).all(axis=1) & np.isfinite(volume)
    mean = (omega[ok] * volume[ok, None]).sum(axis=0) / volume[ok].sum()
    return np.linalg.norm(omega - mean, axis=1)


@public(accessor="dataset")
def lavd(ds, t0, t1, *, method="corrected", eps_A=0.0):
    """The LAVD of every particle over ``[t0, t1]`` (Haller et al. 2016).

    Parameters
    ----------
    ds : xarray.Dataset
        A history; the frames nearest ``t0`` and ``t1`` and all between are used, one at a
        time. ``t1 < t0`` integrates backwards (the value is the same integral).
    method, eps_A :
        The VGT estimate and its eq. 28 smoothing (default none: LAVD is itself an average).

    Returns
    -------
    xarray.DataArray
        ``lavd`` (particle,), dimensionless (vorticity [s-1] times time [s]); NaN for
        particles without a VGT in some frame of the interval (walls, tracers, absent).
        Attributes ``t0``, ``t1`` (the frame times used) and the definition.
    """
    times = np.asarray(ds["time"].values, dtype=np.float64)
    frames = _frame_range(ds, float(t0), float(t1))
    total = np.zeros(ds.sizes["particle"])
    previous = None
    for k, index in enumerate(frames):
        dev = _deviation(ds.isel(time=index).load(), method, eps_A)
        if previous is not None:
            total += 0.5 * (previous + dev) * abs(times[index] - times[frames[k - 1]])
        previous = dev
    return xr.DataArray(
        total, dims=("particle",), coords={"particle": ds["particle"].values}, name="lavd",
        attrs={"long_name": "Lagrangian-averaged vorticity deviation, int |omega - "
                            "<omega>| dt along the particle's trajectory (Haller et al. "
                            "2016)",
               "units": "1", "t0": float(times[frames[0]]), "t1": float(times[frames[-1]]),
               "method": method, "eps_A": float(eps_A),
               "comment": "<omega>: volume-weighted mean over the particles with a VGT; "
                          "trapezoid rule over the frames; see flowstruct.lavd"})


def _path(vertices):
    """A :class:`matplotlib.path.Path`; matplotlib is imported only by :func:`lavd_eddies`,
    so that importing flowstruct does not."""
    from matplotlib.path import Path as MatplotlibPath

    return MatplotlibPath(vertices)


def _polygon_area(xy):
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _closed_curve_around(lines, point, closure):
    """The closed polyline among ``lines`` that encloses ``point``, or None."""
    for xy in lines:
        if len(xy) < 4 or np.hypot(*(xy[0] - xy[-1])) > closure:
            continue
        if _path(xy).contains_point(point):
            return xy
    return None


def _maxima(field, window):
    finite = np.where(np.isfinite(field), field, -np.inf)
    peak = (finite == ndimage.maximum_filter(finite, size=window, mode="nearest"))
    peak &= np.isfinite(field)
    iy, ix = np.nonzero(peak)
    order = np.argsort(-field[iy, ix])
    return iy[order], ix[order]


def _eddy_boundary(lines, levels, centre, others, deficiency, closure, min_area):
    """Outermost closed level curve round ``centre`` that is nearly convex and holds no
    other maximum: ``(curve, level, area, deficiency)`` or None. ``lines(level)`` gives
    a level's polylines."""
    best = None
    for level in levels:  # descending: each curve found encloses the previous ones
        xy = _closed_curve_around(lines(level), centre, closure)
        if xy is None:
            continue
        path = _path(xy)
        if len(others) and path.contains_points(others).any():
            break  # the curves are nested: every lower one holds that maximum too
        area = _polygon_area(xy)
        if area < min_area:
            continue
        hull = ConvexHull(xy).volume  # in 2D: the hull's area
        lack = (hull - area) / area
        if lack <= deficiency:
            best = (xy, level, area, lack)
    return best


@public
def lavd_eddies(ds, field, *, t0=None, deficiency=0.01, resolution=None, levels=100,
                window=None, min_area=None):
    """Rotationally coherent vortices from a LAVD field (Haller et al. 2016, section 5).

    Parameters
    ----------
    ds : xarray.Dataset
        The history the field was computed on.
    field : xarray.DataArray
        :func:`lavd` (particle,); its ``t0`` attribute chooses the frame of the positions
        unless ``t0`` is given.
    deficiency : float
        Largest convexity deficiency ``(hull area - area) / area`` of a boundary (2D).
    resolution : float, optional
        Grid spacing for the 2D interpolation [m] (default half the particle spacing,
        or ``h / 2``).
    levels : int
        Number of LAVD levels tried, evenly spaced between the field's maximum and minimum.
    window : int, optional
        Side of the square (grid cells) a maximum must be the largest value in (default
        the cells in 4 h).
    min_area : float, optional
        Smallest boundary area [m2] (default the area of a kernel support, ``pi (2h)^2``).

    Returns
    -------
    xarray.Dataset
        2D: on dim ``eddy``, ``centre (eddy, space)``, ``lavd_max``, ``level`` (the
        boundary's LAVD value), ``area``, ``convexity_deficiency``, ``boundary (eddy,
        vertex, space)`` (NaN padded) and ``eddy (particle)``: the eddy each particle is
        in at t0 (-1: none). 3D: ``centre``, ``lavd_max`` and ``core_particle`` of the LAVD
        maxima (the particles whose LAVD is largest within 4 h).
    """
    t0 = float(field.attrs.get("t0", ds["time"].values[0])) if t0 is None else float(t0)
    frame = ds.isel(time=frame_index(ds, t0, what="lavd_eddies: t0"))
    x = np.asarray(frame.position.values, dtype=np.float64)
    value = np.asarray(field.values, dtype=np.float64)
    ok = np.isfinite(value) & np.isfinite(x).all(axis=1)
    h = float(ds.attrs["smoothing_length"])
    if x.shape[1] == 3:
        return _cores_3d(frame, x, value, ok, h)
    spacing = float(ds.attrs.get("spacing", h))
    resolution = 0.5 * min(spacing, h) if resolution is None else float(resolution)
    lo, hi = x[ok].min(axis=0), x[ok].max(axis=0)
    gx = np.arange(lo[0], hi[0] + 0.5 * resolution, resolution)
    gy = np.arange(lo[1], hi[1] + 0.5 * resolution, resolution)
    X, Y = np.meshgrid(gx, gy)
    Z = griddata(x[ok], value[ok], (X, Y), method="linear")
    window = window or max(3, round(4.0 * h / resolution) | 1)
    min_area = np.pi * (2.0 * h) ** 2 if min_area is None else float(min_area)
    iy, ix = _maxima(Z, window)
    peaks = np.stack([gx[ix], gy[iy]], axis=1)
    import contourpy

    generator = contourpy.contour_generator(X, Y, np.ma.masked_invalid(Z))
    # One set of levels for every maximum, each level's curves traced once.
    values = np.linspace(float(np.nanmax(Z)), float(np.nanmin(Z)), levels + 1)[1:-1]
    cache = {}

    def lines(level):
        if level not in cache:
            cache[level] = generator.lines(level)
        return cache[level]

    found = []
    for k, centre in enumerate(peaks):
        top = Z[iy[k], ix[k]]
        best = _eddy_boundary(lines, values[values < top], centre,
                              np.delete(peaks, k, axis=0), deficiency, 2.0 * resolution,
                              min_area)
        if best is not None:
            found.append((centre, top) + best)
    return _eddies_dataset(found, x, ok, frame, field)


def _eddies_dataset(found, x, ok, frame, field):
    n = len(found)
    width = max((len(f[2]) for f in found), default=0)
    boundary = np.full((n, width, 2), np.nan)
    inside = np.full(x.shape[0], -1, dtype=np.int32)
    for k, f in enumerate(found):
        boundary[k, :len(f[2])] = f[2]
        hit = _path(f[2]).contains_points(np.where(ok[:, None], x, np.inf)) & (inside < 0)
        inside[hit] = k
    area_units = "m2"
    return xr.Dataset(
        {
            "centre": (("eddy", "space"), np.array([f[0] for f in found]).reshape(n, 2),
                       {"long_name": "eddy centre: the LAVD maximum at t0", "units": "m"}),
            "lavd_max": (("eddy",), np.array([f[1] for f in found], dtype=np.float64),
                         {"long_name": "LAVD at the centre", "units": "1"}),
            "level": (("eddy",), np.array([f[3] for f in found], dtype=np.float64),
                      {"long_name": "LAVD level of the boundary", "units": "1"}),
            "area": (("eddy",), np.array([f[4] for f in found], dtype=np.float64),
                     {"long_name": "area inside the boundary", "units": area_units}),
            "convexity_deficiency": (("eddy",), np.array([f[5] for f in found],
                                                         dtype=np.float64),
                                     {"long_name": "(convex hull area - area) / area",
                                      "units": "1"}),
            "boundary": (("eddy", "vertex", "space"), boundary,
                         {"long_name": "eddy boundary at t0: closed LAVD level curve",
                          "units": "m"}),
            "eddy": (("particle",), inside,
                     {"long_name": "eddy each particle is in at t0 (-1: none)",
                      "units": "1"}),
        },
        coords={"particle": frame["particle"].values, "space": frame["space"].values},
        attrs={"t0": float(frame["time"].values), "t1": field.attrs.get("t1", np.nan),
               "method": "outermost closed nearly convex LAVD level curve round a "
                         "maximum (Haller et al. 2016); see flowstruct.lavd"},
    )


def _cores_3d(frame, x, value, ok, h):
    """LAVD maxima in 3D: particles whose LAVD is the largest within 4 h."""
    rows = np.flatnonzero(ok)
    tree = cKDTree(x[rows])
    cores = []
    for i, near in enumerate(tree.query_ball_point(x[rows], 4.0 * h)):
        if value[rows[i]] >= value[rows[near]].max() and len(near) > 1:
            cores.append(rows[i])
    cores = np.array(sorted(cores, key=lambda r: -value[r]), dtype=np.int64)
    return xr.Dataset(
        {"centre": (("eddy", "space"), x[cores].reshape(-1, 3),
                    {"long_name": "vortex core: a LAVD maximum at t0", "units": "m"}),
         "lavd_max": (("eddy",), value[cores], {"long_name": "LAVD at the core",
                                                "units": "1"}),
         "core_particle": (("eddy",), frame["particle"].values[cores],
                           {"long_name": "id of the core particle"})},
        coords={"space": frame["space"].values},
        attrs={"method": "particles whose LAVD is the largest within 4 h (Haller et al. "
                         "2016); see flowstruct.lavd"})
