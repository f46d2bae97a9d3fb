"""Measurements of labelled flow structures (:func:`flowstruct.label_structures`).

Definitions and their reasons: ``docs/method.md §7``. Every quantity is a sum over a
structure's particles weighted by their volume ``V_a = m_a / rho_a`` (the SPH quadrature):
in 2D the volume is an area per unit depth (mass per unit depth over density), so
``sum omega V`` is the circulation (Stokes: the area integral of vorticity is the
circulation round the boundary).

A frame costs two compiled passes over its particles whatever the number of structures
(numba; per-structure sums over blocks of particles, then the blocks' sums added, which
keeps the rounding of a large structure's sums small). The first pass forms, per particle
and without temporaries, the vorticity, strain rate and invariants (``_from_contractions``
of ``vgt_loops.vgt_contractions``, the formulas of :func:`flowstruct.invariants`) and adds
them up; the second adds the second moments about the centroids the first gave. On a 1M-particle frame this took 0.13 CPU-s
against 0.35 for the ``numpy.bincount`` reductions it replaced
(``benchmarks/structures_throughput.py``), with values equal to theirs to rounding (5e-13
relative: the additions come in another order). The passes are serial: run in parallel
(``prange`` over the blocks) they took more CPU time on the loaded 2-core machine and
compiled in 7.7 CPU-s instead of 2.7, which every fresh checkout (CI's notebooks) pays.

Periodic axes: the centroid is the circular mean (the angle ``2 pi (x - lower) / L`` is
averaged as a unit vector), which is right for a structure that straddles the boundary
and needs no choice of where to cut; second moments are taken about it with minimum-image
separations.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
import xarray as xr

from ..eulerian.invariants import _from_contractions, invariants
from ..gradients.periodic import periodic_box
from .labels import _vgt
from ..gradients.vgt_loops import vgt_contractions, vgt_finite_tensor
from ..api import public

# -- the compiled passes ---------------------------------------------------------------------


def _columns(dim):
    """Column offsets of the first pass's per-structure sums: ``(position, velocity,
    vorticity, strain, invariants, width)``; columns 0-2 hold the count, the volume and the
    volume of the particles with a VGT."""
    position = 3                      # V x, or V cos and V sin on a periodic axis: 2 each
    velocity = position + 2 * dim
    omega = velocity + dim
    strain = omega + (1 if dim == 2 else 3)
    inv = strain + 1
    return position, velocity, omega, strain, inv, inv + (3 if dim == 2 else 4)


class _Particles(NamedTuple):
    """What the first pass reads per particle: ``label`` (N,) int64 (-1: in no
    structure), ``position`` (N, d), ``volume`` (N,), ``velocity`` (N, d) and the VGT
    ``gradient`` (N, d, d), all float64."""

    label: np.ndarray
    position: np.ndarray
    volume: np.ndarray
    velocity: np.ndarray
    gradient: np.ndarray


class _Axes(NamedTuple):
    """The domain's ``lower`` corner, axis ``length`` and ``periodic`` flags, (d,) each."""

    lower: np.ndarray
    length: np.ndarray
    periodic: np.ndarray


@numba.njit(cache=True, inline="always")
def _add_place(row, p, V, particles, axes, columns):
    """Count particle ``p`` (volume ``V``) in its structure's ``row``: the count, the
    volume, ``V x`` (``V cos``, ``V sin`` of the angle on a periodic axis) and ``V v``."""
    x, v = particles.position, particles.velocity
    lower, length, periodic = axes
    position, velocity = columns[0], columns[1]
    row[0] += 1.0
    row[1] += V
    for k in range(x.shape[1]):
        if periodic[k]:
            angle = 2.0 * np.pi * (x[p, k] - lower[k]) / length[k]
            row[position + 2 * k] += V * np.cos(angle)
            row[position + 2 * k + 1] += V * np.sin(angle)
        else:
            row[position + 2 * k] += V * x[p, k]
        row[velocity + k] += V * v[p, k]


@numba.njit(cache=True, inline="always")
def _add_gradient(row, p, V, a, columns):
    """Add the VGT ``a[p]`` (every component finite) of particle ``p`` to ``row``: the
    volume with a VGT, ``V omega``, ``V |S|`` and ``V`` times the invariants
    (:func:`flowstruct.eulerian.invariants._from_contractions` of
    :func:`flowstruct.gradients.vgt_loops.vgt_contractions`)."""
    dim = a.shape[1]
    omega, strain, inv = columns[2], columns[3], columns[4]
    row[2] += V
    if dim == 2:
        row[omega] += V * (a[p, 1, 0] - a[p, 0, 1])
    else:
        row[omega] += V * (a[p, 2, 1] - a[p, 1, 2])
        row[omega + 1] += V * (a[p, 0, 2] - a[p, 2, 0])
        row[omega + 2] += V * (a[p, 1, 0] - a[p, 0, 1])
    norm2 = 0.0
    for i in range(dim):
        for j in range(dim):
            sym = 0.5 * (a[p, i, j] + a[p, j, i])
            norm2 += sym * sym
    row[strain] += V * np.sqrt(norm2)
    trace, trace_square, det = vgt_contractions(a, p, 0.0)
    P, Q, R, delta = _from_contractions(trace, trace_square, det, dim, True, row)
    row[inv] += V * P
    row[inv + 1] += V * Q
    if dim == 2:
        row[inv + 2] += V * delta
    else:
        row[inv + 2] += V * R
        row[inv + 3] += V * delta


@numba.njit(cache=True, inline="always")
def _counted(label, volume, x, p):
    """Whether particle ``p`` counts in its structure's sums: labelled (>= 0), with a finite
    volume and position."""
    if label[p] < 0 or not np.isfinite(volume[p]):
        return False
    finite = True
    for k in range(x.shape[1]):
        finite &= np.isfinite(x[p, k])
    return finite


@numba.njit(cache=True)
def _first_pass(particles, axes, columns, bounds):
    """Per block of particles (``bounds``), per structure: the volume-weighted sums of
    position (circular on periodic axes), velocity, vorticity, strain rate and invariants
    (a :class:`_Particles`, on :class:`_Axes`). A particle counts where its label is >= 0
    and its volume and position are finite; its VGT sums only where the whole tensor is
    finite (others weigh nothing in those means). ``columns``: :func:`_columns` and the
    number of structures."""
    label, x, volume = particles.label, particles.position, particles.volume
    out = np.zeros((bounds.size - 1, columns[6], columns[5]))
    for block in range(bounds.size - 1):
        acc = out[block]
        for p in range(bounds[block], bounds[block + 1]):
            if not _counted(label, volume, x, p):
                continue
            s, V = label[p], volume[p]
            row = acc[s]
            _add_place(row, p, V, particles, axes, columns)
            if vgt_finite_tensor(particles.gradient, p):
                _add_gradient(row, p, V, particles.gradient, columns)
    return out


@numba.njit(cache=True)
def _moment_pass(label, x, volume, centre, period, bounds):
    """Per block, per structure: ``sum V d_i d_j`` (i <= j, row by row) over the counted
    particles, ``d`` the minimum-image separation from the structure's centroid."""
    count, dim = centre.shape
    out = np.zeros((bounds.size - 1, count, dim * (dim + 1) // 2))
    d = np.empty((bounds.size - 1, dim))
    for block in range(bounds.size - 1):
        acc = out[block]
        sep = d[block]
        for p in range(bounds[block], bounds[block + 1]):
            if not _counted(label, volume, x, p):
                continue
            s, V = label[p], volume[p]
            for k in range(dim):
                sep[k] = x[p, k] - centre[s, k]
                if period[k] > 0:
                    sep[k] -= period[k] * np.floor(sep[k] / period[k] + 0.5)
            c = 0
            for i in range(dim):
                for j in range(i, dim):
                    acc[s, c] += V * sep[i] * sep[j]
                    c += 1
    return out


def _blocks(n, count, width):
    """Particle ranges of the compiled passes' blocks: as many as the per-block sums allow
    in about 32 MB, at most 64, each of at least 4096 particles."""
    blocks = min(64, max(1, n // 4096), max(1, (4 << 20) // max(1, count * width)))
    return np.linspace(0, n, blocks + 1).astype(np.int64)


def _centroid(first, total, count, box):
    """Volume-weighted centroid per structure, circular on periodic axes."""
    d = box.periodic.size
    centre = np.empty((count, d))
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(d):
            if box.periodic[k]:
                length = box.upper[k] - box.lower[k]
                c, s = first[:, 3 + 2 * k], first[:, 4 + 2 * k]
                mean = np.mod(np.arctan2(s, c), 2.0 * np.pi)
                centre[:, k] = box.lower[k] + length * mean / (2.0 * np.pi)
            else:
                centre[:, k] = first[:, 3 + 2 * k] / total
    return centre


def _inertia(moment_sums, total, count, dim):
    """Principal axes (count, axis, space) and semi-axis lengths of the structures'
    second-moment tensors ``C = sum V d d^T / sum V`` (d: separation from the centroid)."""
    moment = np.empty((count, dim, dim))
    c = 0
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in range(dim):
            for j in range(i, dim):
                moment[:, i, j] = moment[:, j, i] = moment_sums[:, c] / total
                c += 1
    eigval = np.full((count, dim), np.nan)
    axes = np.full((count, dim, dim), np.nan)
    ok = np.isfinite(moment).all(axis=(1, 2))
    if ok.any():
        w, v = np.linalg.eigh(moment[ok])
        w, v = w[:, ::-1], v[:, :, ::-1]  # largest first
        # eigh's eigenvectors have an arbitrary sign: make each one's largest component
        # positive, so the same structure gets the same axes every time.
        big = np.take_along_axis(v, np.abs(v).argmax(axis=1)[:, None, :], axis=1)
        v = v * np.where(big < 0, -1.0, 1.0)
        eigval[ok] = w
        axes[ok] = np.swapaxes(v, 1, 2)  # (structure, axis, space)
    # Semi-axes of the uniform ellipse / ellipsoid with these second moments: a^2 / (d+2).
    length = np.sqrt(np.maximum(eigval, 0.0) * (dim + 2))
    return axes, length


def _invariant_attrs(dim):
    """Names and attributes of :func:`flowstruct.invariants` for a ``dim``-D VGT in s-1."""
    tensor = xr.DataArray(np.zeros((1, dim, dim)), dims=("particle", "i", "j"),
                          attrs={"units": "s-1"})
    inv = invariants(tensor)
    return {name: dict(inv[name].attrs) for name in inv.data_vars}


def _frame_properties(frame, label, A, box):
    """The per-structure sums of one frame (two compiled passes over its particles): a dict
    of name -> array (count, ...)."""
    x = np.ascontiguousarray(frame.position.values, dtype=np.float64)
    volume = np.ascontiguousarray(frame.mass.values / frame.density.values, dtype=np.float64)
    label = np.ascontiguousarray(label, dtype=np.int64)
    count = int(label.max()) + 1 if label.size and label.max() >= 0 else 0
    dim = x.shape[1]
    v = np.ascontiguousarray(frame.velocity.values, dtype=np.float64)
    a = np.ascontiguousarray(A, dtype=np.float64)
    periodic = np.asarray(box.periodic, dtype=np.bool_)
    if periodic.any():
        lower = np.asarray(box.lower, dtype=np.float64)
        length = np.where(periodic, np.asarray(box.upper, dtype=np.float64) - lower, 1.0)
    else:  # a box without periodic axes may have no bounds
        lower, length = np.zeros(dim), np.ones(dim)
    bounds = _blocks(label.size, count, _columns(dim)[-1])
    columns = np.array(_columns(dim) + (count,), dtype=np.int64)
    first = _first_pass(_Particles(label, x, volume, v, a), _Axes(lower, length, periodic),
                        columns, bounds).sum(axis=0)
    _, velocity, omega, strain, inv, _ = _columns(dim)
    total, total_a = first[:, 1], first[:, 2]
    out = {"n_particles": np.rint(first[:, 0]).astype(np.int64), "volume": total}
    out["centroid"] = _centroid(first, total, count, box)
    moments = _moment_pass(label, x, volume, out["centroid"],
                           np.asarray(box.period, dtype=np.float64), bounds).sum(axis=0)
    out["principal_axes"], out["axis_length"] = _inertia(moments, total, count, dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["mean_velocity"] = first[:, velocity:velocity + dim] / total[:, None]
        if dim == 2:
            out["circulation"] = first[:, omega]
        else:
            mean = first[:, omega:omega + 3] / total_a[:, None]
            out["mean_vorticity"] = mean
            norm = np.linalg.norm(mean, axis=1, keepdims=True)
            out["vorticity_axis"] = mean / np.where(norm > 0, norm, np.nan)
        out["mean_strain_rate"] = first[:, strain] / total_a
        names = _invariant_attrs(dim)
        for k, name in enumerate(names):
            out[f"mean_{name}"] = first[:, inv + k] / total_a
    return out, names


_ATTRS = {
    "n_particles": ("number of particles in the structure", "1"),
    "volume": ("structure volume, sum of m/rho (2D: area per unit depth)", None),
    "centroid": ("volume-weighted centroid (circular mean on periodic axes)", "m"),
    "principal_axes": (("principal axes of the structure's second-moment (inertia) tensor, "
                       "largest first, unit vectors"), "1"),
    "axis_length": (("semi-axes of the uniform ellipse/ellipsoid with the same second "
                    "moments, sqrt((d + 2) eigenvalue)"), "m"),
    "mean_velocity": ("volume-weighted mean velocity", "m s-1"),
    "circulation": ("circulation, area integral of vorticity: sum omega_z m/rho", "m2 s-1"),
    "mean_vorticity": ("volume-weighted mean vorticity vector", "s-1"),
    "vorticity_axis": ("direction of the mean vorticity (the structure's rotation axis)",
                       "1"),
    "mean_strain_rate": (("volume-weighted mean strain rate |S| (Frobenius norm of the "
                         "symmetric part of the VGT)"), "s-1"),
}


def _dims(name, dim):
    if name == "principal_axes":
        return ("time", "structure", "axis", "space")
    if name == "axis_length":
        return ("time", "structure", "axis")
    if name in ("centroid", "mean_velocity", "mean_vorticity", "vorticity_axis"):
        return ("time", "structure", "space")
    return ("time", "structure")


def _stack(frames, count, dim):
    """Per-frame dicts of (n_k, ...) arrays -> (time, count, ...) arrays, NaN/0 padded."""
    out = {}
    for name in frames[0]:
        first = frames[0][name]
        integer = name == "n_particles"
        array = np.full((len(frames), count) + first.shape[1:], 0 if integer else np.nan,
                        dtype=np.int64 if integer else np.float64)
        for t, f in enumerate(frames):
            array[t, :f[name].shape[0]] = f[name]
        out[name] = array
    return out


@public(accessor="dataset")
def structure_properties(ds, labels, *, vgt=None, eps_A=None, method=None):
    """Size, place, shape, rotation and invariants of every structure in every frame.

    Parameters
    ----------
    ds : xarray.Dataset
        The history the labels belong to.
    labels : xarray.DataArray
        From :func:`flowstruct.label_structures` (``(time, particle)``, ``-1`` for none).
    vgt : xarray.DataArray, optional
        The VGT (smoothed, not normalised) to measure rotation and strain with; default:
        computed again with the ``eps_A`` and ``method`` recorded in ``labels.attrs``
        (passing the one the labels were made from saves that).

    Returns
    -------
    xarray.Dataset
        Dims ``(time, structure)`` (``structure`` as many as the most in any frame; NaN, or
        ``n_particles = 0``, where a frame has fewer): ``n_particles``, ``volume``,
        ``centroid (time, structure, space)``, ``principal_axes (time, structure, axis,
        space)`` and ``axis_length``, ``mean_velocity``, in 2D ``circulation``, in 3D
        ``mean_vorticity`` and ``vorticity_axis``; ``mean_strain_rate`` and the
        volume-weighted means ``mean_P``, ``mean_Q`` (, ``mean_R``), ``mean_Delta`` of the
        invariants of the (unnormalised) VGT. Frames are computed one at a time.
    """
    eps_A = labels.attrs.get("eps_A", 0.5) if eps_A is None else eps_A
    method = labels.attrs.get("method", "corrected") if method is None else method
    single = "time" not in labels.dims
    if single:
        labels = labels.expand_dims("time")
        if vgt is not None and "time" not in vgt.dims:
            vgt = vgt.expand_dims("time")
    if "time" not in ds.dims:
        ds = ds.expand_dims("time")
    dimension = int(ds.attrs.get("dimension", ds.sizes["space"]))
    box = periodic_box(ds.attrs, dimension)
    frames, inv = [], None
    for t in range(labels.sizes["time"]):
        frame = ds.isel(time=t).load()
        if vgt is None:
            A = _vgt(frame, eps_A, method).values
        else:  # one frame's VGT serves a history of one frame
            A = (vgt.isel(time=t) if "time" in vgt.dims else vgt).values
        values, inv = _frame_properties(frame, np.asarray(labels.isel(time=t).values), A,
                                        box)
        frames.append(values)
    count = max((f["n_particles"].size for f in frames), default=0)
    data = _stack(frames, count, dimension)
    out = xr.Dataset(coords={"time": labels["time"].values if "time" in labels.coords
                             else np.arange(labels.sizes["time"]),
                             "structure": np.arange(count),
                             "space": ds["space"].values, "axis": np.arange(dimension)})
    area = "m2" if dimension == 2 else "m3"
    for name, array in data.items():
        if name.startswith("mean_") and name[5:] in inv:
            long_name = "volume-weighted mean of " + inv[name[5:]]["long_name"]
            units = inv[name[5:]]["units"]
        else:
            long_name, units = _ATTRS[name]
        out[name] = (_dims(name, dimension), array,
                     {"long_name": long_name, "units": units or area})
    out.attrs = {"kind": labels.attrs.get("kind", ""), "dimension": dimension,
                 "period": box.period,  # per axis, 0 where not periodic (for plots)
                 **({"gravity": np.asarray(ds.attrs["gravity"], dtype=np.float64)}
                    if "gravity" in ds.attrs else {}),  # the figures' side view
                 "comment": "per-structure volume-weighted sums (V = m/rho); see "
                            "flowstruct.structure_properties"}
    return out.isel(time=0) if single else out
