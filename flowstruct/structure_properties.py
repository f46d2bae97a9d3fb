"""Measurements of labelled flow structures (:func:`flowstruct.label_structures`).

Every quantity is a sum over a structure's particles weighted by their volume
``V_a = m_a / rho_a`` (the SPH quadrature, ``docs/method.md``): in 2D the volume is an area
per unit depth (mass per unit depth over density), so ``sum omega V`` is the circulation
(Stokes: the area integral of vorticity is the circulation round the boundary). The
per-frame reductions are ``numpy.bincount`` over the labels, so a frame costs a few passes
over its particles whatever the number of structures.

Periodic axes: the centroid is the circular mean (the angle ``2 pi (x - lower) / L`` is
averaged as a unit vector), which is right for a structure that straddles the boundary
and needs no choice of where to cut; second moments are taken about it with minimum-image
separations.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .criteria import vorticity
from .invariants import invariants
from .periodic import minimum_image, periodic_box
from .structure_labels import _vgt


def _sums(labels, weights, count):
    return np.bincount(labels, weights=weights, minlength=count)[:count]


def _centroid(x, label, volume, total, count, box):
    """Volume-weighted centroid per structure, circular on periodic axes."""
    d = x.shape[1]
    centre = np.empty((count, d))
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(d):
            if box.periodic[k]:
                length = box.upper[k] - box.lower[k]
                angle = 2.0 * np.pi * (x[:, k] - box.lower[k]) / length
                c = _sums(label, volume * np.cos(angle), count)
                s = _sums(label, volume * np.sin(angle), count)
                mean = np.mod(np.arctan2(s, c), 2.0 * np.pi)
                centre[:, k] = box.lower[k] + length * mean / (2.0 * np.pi)
            else:
                centre[:, k] = _sums(label, volume * x[:, k], count) / total
    return centre


def _inertia(x, centre, label, volume, total, count, box):
    """Principal axes (count, axis, space) and semi-axis lengths of the structures'
    second-moment tensors ``C = sum V d d^T / sum V`` (d: separation from the centroid)."""
    dim = x.shape[1]
    sep = minimum_image(x - centre[label], box.period)
    moment = np.empty((count, dim, dim))
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in range(dim):
            for j in range(i, dim):
                moment[:, i, j] = moment[:, j, i] = _sums(
                    label, volume * sep[:, i] * sep[:, j], count) / total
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


def _frame_properties(frame, label, A, box):
    """The per-structure sums of one frame: a dict of name -> array (count, ...)."""
    x = np.asarray(frame.position.values, dtype=np.float64)
    volume = np.asarray(frame.mass.values / frame.density.values, dtype=np.float64)
    rows = np.flatnonzero((label >= 0) & np.isfinite(volume) & np.isfinite(x).all(axis=1))
    count = int(label.max()) + 1 if label.size and label.max() >= 0 else 0
    lab, x, volume = label[rows], x[rows], volume[rows]
    a = np.asarray(A, dtype=np.float64)[rows]
    fine = np.isfinite(a).all(axis=(1, 2))
    wa = np.where(fine, volume, 0.0)  # particles without a VGT weigh nothing in its means
    a = np.where(fine[:, None, None], a, 0.0)
    total = _sums(lab, volume, count)
    total_a = _sums(lab, wa, count)
    out = {"n_particles": np.bincount(lab, minlength=count)[:count], "volume": total}
    out["centroid"] = _centroid(x, lab, volume, total, count, box)
    out["principal_axes"], out["axis_length"] = _inertia(x, out["centroid"], lab, volume,
                                                         total, count, box)
    v = np.asarray(frame.velocity.values, dtype=np.float64)[rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        out["mean_velocity"] = np.stack(
            [_sums(lab, volume * v[:, k], count) / total for k in range(v.shape[1])], -1)
        tensor = xr.DataArray(a, dims=("particle", "i", "j"), attrs={"units": "s-1"})
        omega = np.asarray(vorticity(tensor).values)
        if omega.ndim == 1:
            out["circulation"] = _sums(lab, wa * omega, count)
        else:
            mean = np.stack([_sums(lab, wa * omega[:, k], count) / total_a
                             for k in range(omega.shape[1])], -1)
            out["mean_vorticity"] = mean
            norm = np.linalg.norm(mean, axis=1, keepdims=True)
            out["vorticity_axis"] = mean / np.where(norm > 0, norm, np.nan)
        strain = np.sqrt(np.sum((0.5 * (a + np.swapaxes(a, 1, 2))) ** 2, axis=(1, 2)))
        out["mean_strain_rate"] = _sums(lab, wa * strain, count) / total_a
        inv = invariants(tensor)
        for name in inv.data_vars:
            out[f"mean_{name}"] = _sums(lab, wa * inv[name].values, count) / total_a
    return out, inv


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
            long_name = "volume-weighted mean of " + inv[name[5:]].attrs["long_name"]
            units = inv[name[5:]].attrs["units"]
        else:
            long_name, units = _ATTRS[name]
        out[name] = (_dims(name, dimension), array,
                     {"long_name": long_name, "units": units or area})
    out.attrs = {"kind": labels.attrs.get("kind", ""), "dimension": dimension,
                 "period": box.period,  # per axis, 0 where not periodic (for plots)
                 "comment": "per-structure volume-weighted sums (V = m/rho); see "
                            "flowstruct.structure_properties"}
    return out.isel(time=0) if single else out
