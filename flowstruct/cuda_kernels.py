"""CUDA kernels for flowstruct's particle analysis: the VGT sums (eq. 27), the smoothing
(eq. 28) and the VGT invariants, one thread per particle.

Used by ``flowstruct.velocity_gradient``, ``smooth_vgt`` and ``invariants`` with
``backend="cuda"``. Each pair loop transcribes its CPU namesake in :mod:`flowstruct.vgt`
(same neighbour order, same operations), and the per-pair maths (``kernel_shape``,
``kernel_shape_dq_over_q``, ``minimum_image``) is the solver's registered source compiled with
``numba.cuda.jit(device=True)`` (:func:`solver.core.jit.cuda_device_functions`). The
neighbour list comes from the host (flowstruct's memoised search), transposed to
``nbr[m, a]`` for coalesced reads. Per-particle work without pairs (the moment-matrix
inversion and conditioning of the corrected VGT) stays on the host.

Import after :func:`solver.core.cuda_target.require_cuda` has passed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from solver.core import kernels, neighbours  # noqa: F401  (registers their primitives)
from solver.core.cuda_target import launch
from solver.core.jit import cuda_device_functions

_dev = cuda_device_functions()
kernel_shape = _dev["kernel_shape"]
kernel_shape_dq_over_q = _dev["kernel_shape_dq_over_q"]
minimum_image = _dev["minimum_image"]


@cuda.jit(device=True)
def _finite_tensor(tensor, a):
    dim = tensor.shape[1]
    for i in range(dim):
        for j in range(dim):
            if not math.isfinite(tensor[a, i, j]):
                return False
    return True


@cuda.jit(cache=True)
def gradient_sums(position, velocity, volume, kind, nbr, count, periodic, length, kernel_id,
                  h, dw_factor, use_boundary, sph, moment):
    """``flowstruct.vgt._gradient_sums`` (eq. 27 and the moment matrix); ``sph`` and
    ``moment`` arrive NaN-filled and fluid rows are overwritten."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != 0:
        return
    for i in range(dim):
        for j in range(dim):
            sph[a, i, j] = 0.0
            moment[a, i, j] = 0.0
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    dw_over_h = dw_factor * inv_h
    for m in range(count[a]):
        b = nbr[m, a]
        if kind[b] == 1 and not use_boundary:
            continue
        d0 = minimum_image(position[a, 0] - position[b, 0], periodic[0], length[0])
        d1 = minimum_image(position[a, 1] - position[b, 1], periodic[1], length[1])
        d2 = 0.0
        if dim == 3:
            d2 = minimum_image(position[a, 2] - position[b, 2], periodic[2], length[2])
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 >= support2 or r2 == 0.0:
            continue
        g = volume[b] * dw_over_h * kernel_shape_dq_over_q(kernel_id, math.sqrt(r2) * inv_h)
        for i in range(dim):
            dv = velocity[b, i] - velocity[a, i]
            di = d0 if i == 0 else (d1 if i == 1 else d2)
            for j in range(dim):
                dj = d0 if j == 0 else (d1 if j == 1 else d2)
                gj = g * dj
                sph[a, i, j] += dv * gj
                moment[a, i, j] -= di * gj


@cuda.jit(cache=True)
def usable_tensors(tensor, kind, usable):
    """Which tensors take part in eq. 28: fluid, every component finite
    (``flowstruct.vgt._smooth``)."""
    a = cuda.grid(1)
    if a < tensor.shape[0]:
        usable[a] = kind[a] == 0 and _finite_tensor(tensor, a)


@cuda.jit(cache=True)
def smooth_step(old, new, usable, position, volume, kind, nbr, count, periodic, length,
                kernel_id, h, w_factor, eps, weights, record):
    """One Jacobi iteration of ``flowstruct.vgt._smooth`` (eq. 28): ``new`` from ``old``,
    ``new_a = old_a (1 - eps W_a) + eps sum_b w_ab old_b``, in the CPU's operation order.
    With ``record`` (the first iteration) it also writes ``D_a = w_factor W_a`` into
    ``weights`` (NaN-filled on arrival) for the stability bound."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n:
        return
    for i in range(dim):
        for j in range(dim):
            new[a, i, j] = old[a, i, j]
    if not usable[a]:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    wsum = 0.0
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    for m in range(count[a]):
        b = nbr[m, a]
        if not usable[b]:
            continue
        r2 = 0.0
        for k in range(dim):
            dk = minimum_image(position[a, k] - position[b, k], periodic[k], length[k])
            r2 += dk * dk
        if r2 >= support2:
            continue
        w = volume[b] * kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
        wsum += w
        s00 += w * old[b, 0, 0]
        s01 += w * old[b, 0, 1]
        s10 += w * old[b, 1, 0]
        s11 += w * old[b, 1, 1]
        if dim == 3:
            s02 += w * old[b, 0, 2]
            s12 += w * old[b, 1, 2]
            s20 += w * old[b, 2, 0]
            s21 += w * old[b, 2, 1]
            s22 += w * old[b, 2, 2]
    if record:
        weights[a] = w_factor * wsum
    c = eps * w_factor
    keep = 1.0 - c * wsum
    new[a, 0, 0] = keep * old[a, 0, 0] + c * s00
    new[a, 0, 1] = keep * old[a, 0, 1] + c * s01
    new[a, 1, 0] = keep * old[a, 1, 0] + c * s10
    new[a, 1, 1] = keep * old[a, 1, 1] + c * s11
    if dim == 3:
        new[a, 0, 2] = keep * old[a, 0, 2] + c * s02
        new[a, 1, 2] = keep * old[a, 1, 2] + c * s12
        new[a, 2, 0] = keep * old[a, 2, 0] + c * s20
        new[a, 2, 1] = keep * old[a, 2, 1] + c * s21
        new[a, 2, 2] = keep * old[a, 2, 2] + c * s22


# ---- host wrappers: numpy in, numpy out ------------------------------------------------------


def _device_list(nbr, count):
    return (cuda.to_device(np.ascontiguousarray(np.asarray(nbr, dtype=np.int32).T)),
            cuda.to_device(np.ascontiguousarray(count, dtype=np.int32)))


def vgt_sums(position, velocity, volume, kind, nbr, count, periodic, length, kernel_id, h,
             dw_factor, use_boundary):
    """``(sph, moment)`` of :func:`gradient_sums` for host arrays (cell order)."""
    n, dim = position.shape
    d_nbr, d_count = _device_list(nbr, count)
    sph = cuda.to_device(np.full((n, dim, dim), np.nan))
    moment = cuda.to_device(np.full((n, dim, dim), np.nan))
    launch(gradient_sums, n, cuda.to_device(position), cuda.to_device(velocity),
           cuda.to_device(volume), cuda.to_device(kind), d_nbr, d_count,
           cuda.to_device(periodic), cuda.to_device(length), int(kernel_id), float(h),
           float(dw_factor), bool(use_boundary), sph, moment)
    return sph.copy_to_host(), moment.copy_to_host()


def smooth(tensor, position, volume, kind, nbr, count, periodic, length, kernel_id, h,
           w_factor, eps, iterations):
    """``(smoothed tensor, D)``: ``iterations`` Jacobi steps of eq. 28 and the off-diagonal
    kernel sums ``D`` of the input tensor (from the first step; NaN where eq. 28 leaves the
    particle alone, all NaN for no iterations), the list and arrays copied to the device
    once."""
    n = position.shape[0]
    d_nbr, d_count = _device_list(nbr, count)
    args = (cuda.to_device(position), cuda.to_device(volume), cuda.to_device(kind), d_nbr,
            d_count, cuda.to_device(periodic), cuda.to_device(length), int(kernel_id),
            float(h), float(w_factor))
    old = cuda.to_device(np.ascontiguousarray(tensor, dtype=np.float64))
    weights = cuda.to_device(np.full(n, np.nan))
    new = cuda.device_array_like(old)
    usable = cuda.device_array(n, dtype=np.bool_)
    d_kind = args[2]
    for it in range(int(iterations)):
        launch(usable_tensors, n, old, d_kind, usable)
        launch(smooth_step, n, old, new, usable, *args, float(eps), weights, it == 0)
        old, new = new, old
    return old.copy_to_host(), weights.copy_to_host()


@cuda.jit(cache=True)
def invariant_inputs(tensor, trace, trace_square, det):
    """Per tensor: ``tr A``, ``tr(A A)`` and ``det A`` (2x2 or 3x3), the three quantities
    :func:`flowstruct.invariants.invariants` forms P, Q, R and Delta from."""
    a = cuda.grid(1)
    if a >= tensor.shape[0]:
        return
    d = tensor.shape[1]
    t = 0.0
    t2 = 0.0
    for i in range(d):
        t += tensor[a, i, i]
        for j in range(d):
            t2 += tensor[a, i, j] * tensor[a, j, i]
    if d == 2:
        det[a] = tensor[a, 0, 0] * tensor[a, 1, 1] - tensor[a, 0, 1] * tensor[a, 1, 0]
    else:
        det[a] = (tensor[a, 0, 0] * (tensor[a, 1, 1] * tensor[a, 2, 2]
                                     - tensor[a, 1, 2] * tensor[a, 2, 1])
                  - tensor[a, 0, 1] * (tensor[a, 1, 0] * tensor[a, 2, 2]
                                       - tensor[a, 1, 2] * tensor[a, 2, 0])
                  + tensor[a, 0, 2] * (tensor[a, 1, 0] * tensor[a, 2, 1]
                                       - tensor[a, 1, 1] * tensor[a, 2, 0]))
    trace[a] = t
    trace_square[a] = t2


def tensor_invariant_inputs(tensor):
    """``(trace, trace_square, det)`` of an ``(N, d, d)`` host array, on the device."""
    tensor = np.ascontiguousarray(tensor, dtype=np.float64)
    n = tensor.shape[0]
    d_tensor = cuda.to_device(tensor)
    out = [cuda.device_array(n) for _ in range(3)]
    launch(invariant_inputs, n, d_tensor, *out)
    return tuple(o.copy_to_host() for o in out)
