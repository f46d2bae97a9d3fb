"""CUDA kernels for flowstruct's particle analysis: the VGT sums (eq. 27), the smoothing
(eq. 28) and the VGT invariants, one thread per particle (``docs/method.md §2``).

Used by ``flowstruct.velocity_gradient``, ``smooth_vgt`` and ``invariants`` with
``backend="cuda"``. The per-particle loop bodies are not transcribed here: they are the
Python sources of :mod:`flowstruct.gradients.vgt_loops` (and the ``kernel_shape_any``,
``kernel_shape_dq_over_q_any``, ``minimum_image`` and the operators of ``solver.core`` they
call), recompiled with
``numba.cuda.jit(device=True)`` by :func:`solver.core.jit.cuda_device_functions`; the CPU
prange loops of :mod:`flowstruct.gradients.gradient` and :mod:`~flowstruct.gradients.smoothing`
call the same bodies, so both do the same operations
in the same order. The kernels below are only the grid shells. The neighbour list comes
from the host (flowstruct's memoised search) as a Fortran-ordered copy, still read
``index[a, m]`` but with ``m`` slowest, for coalesced reads. Per-particle work without
pairs (the moment-matrix inversion and conditioning of the corrected VGT) stays on the host.

Import after :func:`solver.core.cuda_target.require_cuda` has passed.
"""

from __future__ import annotations

import numpy as np
from numba import cuda

from solver.core.cuda_target import launch
from solver.core.jit import cuda_device_functions
from solver.core.neighbours import PairBox, PairList
from solver.core.schema import KIND_FLUID

# Importing vgt_loops registers its loop bodies and the solver primitives they call.
from .vgt_loops import Frame, PairInputs

_dev = cuda_device_functions()  # after the imports above: their primitives are registered
_gradient_sums = _dev["vgt_gradient_sums"]
_store_moment = _dev["vgt_store_moment"]
_usable = _dev["vgt_usable"]
_smooth_particle = _dev["vgt_smooth_particle"]
_contractions = _dev["vgt_contractions"]


@cuda.jit(cache=True)
def gradient_sums(pairs, velocity, use_boundary, sph, moment):
    """Eq. 27 and the moment matrix (:func:`flowstruct.gradients.vgt_loops.vgt_gradient_sums`) of
    every fluid particle; ``sph`` and ``moment`` arrive NaN-filled and fluid rows are
    overwritten; ``pairs`` is a :class:`flowstruct.gradients.vgt_loops.PairInputs` of device
    arrays."""
    a = cuda.grid(1)
    kind = pairs.frame.kind
    if a >= kind.shape[0] or kind[a] != KIND_FLUID:
        return
    _store_moment(moment, a, _gradient_sums(a, pairs, velocity, use_boundary, sph))


@cuda.jit(cache=True)
def usable_tensors(tensor, kind, usable):
    """Which tensors take part in eq. 28 (:func:`flowstruct.gradients.vgt_loops.vgt_usable`)."""
    a = cuda.grid(1)
    if a < tensor.shape[0]:
        usable[a] = _usable(tensor, kind, a)


@cuda.jit(cache=True)
def smooth_step(old, new, usable, pairs, eps, weights, record):
    """One Jacobi iteration of eq. 28 (:func:`flowstruct.gradients.vgt_loops.vgt_smooth_particle`):
    ``new`` from ``old``. With ``record`` (the first iteration) it also writes ``D_a``
    into ``weights`` (NaN-filled on arrival) for the stability bound."""
    a = cuda.grid(1)
    if a >= old.shape[0]:
        return
    d = _smooth_particle(a, old, new, usable, pairs, eps)
    if record:
        weights[a] = d


# ---- host wrappers: numpy (records of numpy arrays) in, numpy out ---------------------------


def _device_records(frame, neighbours, box):
    """The records with their arrays copied to the device; the list Fortran-ordered
    (``index[a, m]`` at ``a + N m``: a warp's threads read adjacent words)."""
    index = np.asfortranarray(np.asarray(neighbours.index, dtype=np.int32))
    return (Frame(*(cuda.to_device(x) for x in frame)),
            PairList(cuda.to_device(index),
                          cuda.to_device(np.ascontiguousarray(neighbours.count,
                                                              dtype=np.int32))),
            PairBox(*(cuda.to_device(x) for x in box)))


def vgt_sums(frame, velocity, neighbours, kernel, box, use_boundary):
    """``(sph, moment)`` of :func:`gradient_sums` for host records (cell order)."""
    n, dim = frame.position.shape
    d_frame, d_neighbours, d_box = _device_records(frame, neighbours, box)
    sph = cuda.to_device(np.full((n, dim, dim), np.nan))
    moment = cuda.to_device(np.full((n, dim, dim), np.nan))
    pairs = PairInputs(d_frame, d_neighbours, kernel, d_box)
    launch(gradient_sums, n, pairs, cuda.to_device(velocity), bool(use_boundary), sph, moment)
    return sph.copy_to_host(), moment.copy_to_host()


def smooth(tensor, frame, neighbours, kernel, box, eps, iterations):
    """``(smoothed tensor, D)``: ``iterations`` Jacobi steps of eq. 28 and the off-diagonal
    kernel sums ``D`` of the input tensor (from the first step; NaN where eq. 28 leaves the
    particle alone, all NaN for no iterations), the list and arrays copied to the device
    once."""
    n = frame.position.shape[0]
    d_frame, d_neighbours, d_box = _device_records(frame, neighbours, box)
    old = cuda.to_device(np.ascontiguousarray(tensor, dtype=np.float64))
    weights = cuda.to_device(np.full(n, np.nan))
    new = cuda.device_array_like(old)
    usable = cuda.device_array(n, dtype=np.bool_)
    pairs = PairInputs(d_frame, d_neighbours, kernel, d_box)
    for it in range(int(iterations)):
        launch(usable_tensors, n, old, d_frame.kind, usable)
        launch(smooth_step, n, old, new, usable, pairs, float(eps), weights, it == 0)
        old, new = new, old
    return old.copy_to_host(), weights.copy_to_host()


@cuda.jit(cache=True)
def invariant_inputs(tensor, trace, trace_square, det):
    """Per tensor: ``tr A``, ``tr(A A)`` and ``det A``
    (:func:`flowstruct.gradients.vgt_loops.vgt_contractions`, in float64), the three quantities
    :func:`flowstruct.eulerian.invariants.invariants` forms P, Q, R and Delta from."""
    a = cuda.grid(1)
    if a < tensor.shape[0]:
        trace[a], trace_square[a], det[a] = _contractions(tensor, a, 0.0)


def tensor_invariant_inputs(tensor):
    """``(trace, trace_square, det)`` of an ``(N, d, d)`` host array, on the device."""
    tensor = np.ascontiguousarray(tensor, dtype=np.float64)
    n = tensor.shape[0]
    d_tensor = cuda.to_device(tensor)
    out = [cuda.device_array(n) for _ in range(3)]
    launch(invariant_inputs, n, d_tensor, *out)
    return tuple(o.copy_to_host() for o in out)
