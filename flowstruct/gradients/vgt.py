"""The velocity gradient tensor (VGT) of SPH particles, its smoothing and normalisation.

``A^ij = d v^i / d x^j`` (eq. 1 of the seed paper) is estimated at every fluid particle
from its neighbours, with the solver's own kernels (:mod:`solver.core.kernels`) and
neighbour list (:func:`solver.core.neighbours.build_neighbour_list`): the analysis sees
exactly the interpolation the solver used, and there is one implementation of both.

Two estimates (``method``):

``"sph"``
    Eq. 27 exactly: ``A_a^ij = sum_b m_b/rho_b (v_b - v_a)^i d_j W_ab``, with
    ``d_j W_ab = dW_ab/dx_a^j`` the plain kernel gradient. Zeroth-order consistent only: on a
    regular lattice a linear field's gradient comes out scaled by the lattice moment (a few
    per cent low for Wendland C2, see ``solver.core.kernels.lattice_gradient_moment``; the
    solver divides its own pressure gradients by that moment, eq. 27 here does not), and
    near free surfaces and walls, where the kernel is truncated, much worse.
``"corrected"`` (default)
    First-order consistent kernel-gradient correction (Bonet & Lok 1999; Randles &
    Libersky 1996): with the moment matrix
    ``M_a^kj = sum_b m_b/rho_b (x_b - x_a)^k d_j W_ab``, eq. 27 applied to a linear field
    ``v = v0 + G x`` gives exactly ``A_sph = G M`` (whatever the particle arrangement), so
    ``A = A_sph M^-1`` recovers ``G`` to round-off. ``M`` is the identity in the continuum.
    The correction and its validity rule are the solver's own
    (:func:`solver.core.operators.moment_inverse`; docs/method.md, "SPH operators"): where
    ``det M <= 0.1 (tr M / d)^d`` (too few, one-sided or collinear neighbours: an
    eigenvalue ratio of ``M`` beyond 38 in 2D, 13 to 32 in 3D) the particle falls back to
    eq. 27 and is flagged.

The result is a :class:`xarray.DataArray` named ``velocity_gradient`` with dims
``(..., particle, i, j)`` (``i``: velocity component, ``j``: derivative direction, both
labelled like ``space``) and a boolean coordinate ``vgt_valid`` on ``(..., particle)``:
True where the particle is a fluid particle whose moment matrix passes the rule.
A coordinate (rather than a second variable of a Dataset) travels with the tensor through
xarray arithmetic, selection, :func:`smooth_vgt`, :func:`normalise_vgt` and
:func:`flowstruct.invariants`, so the flag cannot get separated from the values it
qualifies. With ``method="sph"`` the flag reports the same neighbourhood test (the values
are eq. 27 everywhere).

Boundary (wall) particles are neighbours by default (``include_boundary=True``): they
carry the wall's no-slip velocity (zero for the solver's fixed walls), so a fluid particle
next to a wall sees the velocity drop to the wall, as the solver's own viscous and XSPH
sums do; without them the kernel is truncated at the wall and the near-wall gradient is
a one-sided estimate that misses the wall's shear. The VGT is computed for fluid
particles only (kind 0); boundary particles, tracers and particles absent from a frame
(NaN position) get NaN.

Degenerate input, decided here and tested in tests/flowstruct_tests/test_vgt_extremes.py:

* A particle with no neighbours (isolated) gets ``A = 0`` from eq. 27 and, its moment
  matrix being zero, ``vgt_valid = False`` with either method (never a division by zero);
  :func:`normalise_vgt` then flags it too. Coincident particles (same position) skip each
  other in the gradient sums (``x_ab = 0`` has no direction and ``grad W`` vanishes there),
  so they get finite values (at each of the pair, what it would get without its twin).
* A NaN velocity (finite position and volume: a corrupt value, not an absent particle)
  makes the VGT NaN, with ``vgt_valid = False``, at that particle and at every fluid
  particle within its kernel support (their sums include ``v_b - v_a``), and nowhere
  else; :func:`smooth_vgt` skips NaN tensors, so smoothing does not spread it further.
  It is deliberately not treated as absent: silently dropping the particle would change
  its neighbours' estimates without a trace, whereas the NaN neighbourhood shows where the
  data are bad.
* Scale: ``A`` is invariant under ``x -> s x, v -> s v`` (and scales as ``s_v / s_x``)
  up to round-off, for ``s`` from 1e-6 to 1e6: the kernel works in ``q = r/h`` and the
  validity rule on the dimensionless ``M`` (and is unchanged by ``M -> c M``).
* Inputs of any float type are computed in float64.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import xarray as xr

from solver.core import schema

from ..api import public
from .gradient import _frame_vgt
from .search import _geometry
from .smoothing import _frame_smooth, _warn_unstable

METHODS = ("corrected", "sph")

#: Where the pair loops run: "cpu" (numba, default) or "cuda" (numba.cuda, the same
#: per-pair kernel maths compiled for the GPU; see flowstruct.gradients.cuda_kernels).
BACKENDS = ("cpu", "cuda")


def _check_backend(backend):
    """Refuse an unknown backend, and "cuda" at once where no GPU can run it."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "cuda":
        from solver.core.cuda_target import require_cuda

        require_cuda()


# -- xarray front ends ---------------------------------------------------------------------


def _per_frame(frame_fn, core_ndims):
    """``frame_fn`` (one frame's numpy arrays in, a tuple of arrays out) looped over the
    leading (time, ...) dims that ``xr.apply_ufunc`` passes, as ``vectorize=True`` would,
    but calling ``frame_fn`` directly on a single frame: numpy's vectorize copies every
    input and result once more (0.16 s of a 1M-particle chain). ``core_ndims``: the number
    of core dims of each input."""

    def looped(*arrays, **kwargs):
        leads = [a.shape[:a.ndim - k] for a, k in zip(arrays, core_ndims)]
        lead = np.broadcast_shapes(*leads)
        if lead == ():
            return frame_fn(*arrays, **kwargs)
        arrays = [np.broadcast_to(a, lead + a.shape[a.ndim - k:])
                  for a, k in zip(arrays, core_ndims)]
        results = None
        for index in np.ndindex(*lead):
            frame = frame_fn(*(a[index] for a in arrays), **kwargs)
            if results is None:
                results = [np.empty(lead + np.shape(x), dtype=np.asarray(x).dtype)
                           for x in frame]
            for out, x in zip(results, frame):
                out[index] = x
        return tuple(results)

    return looped


_CORE_DIMS = (schema.PARTICLE_DIM, schema.SPACE_DIM, "i", "j")


def _whole_core_dims(*arrays):
    """Dask chunks must hold whole core dimensions (a frame's particles and components:
    ``open_history`` stacks ``x``, ``y``, ``z`` into one chunk each along ``space``)."""
    return [a.chunk({d: -1 for d in a.dims if d in _CORE_DIMS}) if a.chunks is not None else a
            for a in arrays]


def _labels(ds):
    return [str(s) for s in ds[schema.SPACE_DIM].values]


def _deprecated_limits(max_condition, min_determinant):
    """``(max_condition, min_determinant)`` as :func:`_frame_vgt` takes them: infinity and
    0 where not given (the rule alone), else the values, with a ``DeprecationWarning``."""
    if max_condition is None and min_determinant is None:
        return math.inf, 0.0
    warnings.warn("velocity_gradient: max_condition and min_determinant are deprecated; "
                  "validity is the solver's rule det M > 0.1 (tr M / d)^d "
                  "(docs/method.md, 'SPH operators'), and the values given are applied on "
                  "top of it", DeprecationWarning, stacklevel=3)
    return (math.inf if max_condition is None else float(max_condition),
            0.0 if min_determinant is None else float(min_determinant))


@public(accessor="dataset", fields=("vgt_valid",))
def velocity_gradient(ds, method="corrected", include_boundary=True, *, max_condition=None,
                      min_determinant=None, backend="cpu"):
    """Velocity gradient tensor ``A^ij = d v^i / d x^j`` (eq. 1) of every fluid particle.

    Parameters
    ----------
    ds : xarray.Dataset
        A particle history (``open_history``/``from_arrays`` layout): one frame (no ``time``
        dimension) or many. Needs ``position``, ``velocity``, ``density``, ``mass``,
        ``kind`` and the attributes ``smoothing_length`` and ``kernel``; the attributes
        ``periodic``, ``domain_lower`` and ``domain_upper`` are used when present (periodic
        images by minimum image). Dask-backed data stay lazy: frames are computed one
        chunk at a time (the particle axis is rechunked to one chunk if it was split).
    method : {"corrected", "sph"}
        ``"sph"``: eq. 27 as written. ``"corrected"``: eq. 27 times the inverse moment
        matrix, exact for linear velocity fields (see the module docstring); falls back
        to eq. 27 where the moment matrix fails the solver's validity rule.
    include_boundary : bool, default True
        Use boundary (wall) particles as neighbours. They carry the wall's no-slip
        velocity, so the wall shear enters the gradient of the fluid next to it.
    max_condition, min_determinant : float, optional
        Deprecated (a ``DeprecationWarning`` where given): validity is the solver's rule,
        ``det M > 0.1 (tr M / d)^d``. Given, they are applied on top of it: a valid
        particle's ``M`` must also have a Frobenius-norm condition number at most
        ``max_condition`` and ``|det M| >= min_determinant`` (``M`` is dimensionless, the
        identity for a full kernel support); the old defaults were 1e6 and 1e-6.
    backend : {"cpu", "cuda"}, default "cpu"
        Where the pair sums of eq. 27 run: numba on the CPU, or numba.cuda on a GPU (the
        same kernel maths compiled for the device; the neighbour search and the correction
        stay on the CPU). "cuda" raises ``RuntimeError`` at once without a usable GPU.
        The results agree to rounding (bitwise under the CUDA simulator).

    Returns
    -------
    xarray.DataArray
        ``velocity_gradient`` with dims ``(..., particle, i, j)``, units ``s-1``; NaN for
        non-fluid and absent particles. Coordinate ``vgt_valid`` (bool, ``(..., particle)``):
        fluid particle whose moment matrix passes the validity rule.
    """
    max_condition, min_determinant = _deprecated_limits(max_condition, min_determinant)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _check_backend(backend)
    labels = _labels(ds)
    dim = len(labels)
    geometry = _geometry(ds.attrs, dim)
    p, s = schema.PARTICLE_DIM, schema.SPACE_DIM
    arrays = _whole_core_dims(ds.position, ds.velocity, ds.density, ds.mass, ds.kind)
    tensor, valid = xr.apply_ufunc(
        _per_frame(_frame_vgt, (2, 2, 1, 1, 1)), *arrays,
        input_core_dims=[[p, s], [p, s], [p], [p], [p]],
        output_core_dims=[[p, "i", "j"], [p]],
        dask="parallelized",
        output_dtypes=[np.float64, bool],
        dask_gufunc_kwargs={"output_sizes": {"i": dim, "j": dim}},
        kwargs={"geometry": geometry, "method": method,
                "include_boundary": include_boundary, "max_condition": max_condition,
                "min_determinant": min_determinant, "backend": backend},
    )
    tensor = tensor.assign_coords(i=("i", labels), j=("j", labels), vgt_valid=valid)
    tensor.coords["vgt_valid"].attrs = {
        "long_name": "VGT correction valid: det M > 0.1 (tr M / d)^d (docs/method.md)",
    }
    tensor.name = "velocity_gradient"
    tensor.attrs = {
        "units": "s-1",
        "long_name": "velocity gradient tensor d v_i / d x_j",
        "method": method,
        "include_boundary": int(bool(include_boundary)),
    }
    return tensor


@public(accessor="after")
def smooth_vgt(A, ds, eps_A, iterations=1, backend="cpu"):
    """The paper's VGT smoothing (eq. 28), applied ``iterations`` times.

    ``A_a <- A_a + eps_A sum_b m_b/rho_b (A_b - A_a) W_ab`` over fluid neighbours ``b``
    with a finite tensor (walls carry no VGT; a NaN tensor is skipped, so it does not spread),
    every particle updated from the previous iterate (Jacobi style), so the result does not
    depend on the particle order. ``eps_A = 0`` returns ``A`` unchanged, bit for bit.

    **Stability.** With ``V_b = m_b/rho_b`` and ``D_a = sum_{b != a} V_b W_ab`` (over the
    neighbours eq. 28 uses; a coincident particle counts, ``a`` itself does not), one step
    is ``A <- (I - eps_A L) A`` with ``L_aa = D_a``, ``L_ab = -V_b W_ab``:

    * ``A_a <- (1 - eps_A D_a) A_a + eps_A sum_{b != a} V_b W_ab A_b``: the weights sum to
      one and are all non-negative exactly when ``eps_A D_a <= 1``. So for
      ``eps_A <= 1 / max_a D_a`` every step is a convex average, no component can exceed
      the previous maximum, and any number of iterations is stable, whatever the particle
      arrangement (Gershgorin: every eigenvalue of ``I - eps_A L`` lies in
      ``[1 - 2 eps_A max_a D_a, 1]``, inside ``[-1, 1]`` while ``eps_A max_a 2 D_a <= 2``).
    * ``L`` is similar to the symmetric ``V^-1/2 G V^-1/2`` (``G`` the graph Laplacian with
      weights ``V_a V_b W_ab``), so its eigenvalues are real, ``>= 0``, and the largest,
      ``lambda_max``, is at least the largest diagonal entry ``max_a D_a`` (Rayleigh
      quotient) and at most ``2 max_a D_a``. The mode of ``lambda_max`` is multiplied by
      ``1 - eps_A lambda_max`` per step, so iterations blow up exactly when
      ``eps_A > 2 / lambda_max``: certainly for ``eps_A > 2 / max_a D_a``.

    The stable limit ``2 / lambda_max`` therefore lies in ``[1, 2] / max_a D_a``. This
    function computes ``max_a D_a`` from the particles' own kernel sums (one pass, cheap)
    and emits a ``UserWarning`` naming ``eps_A`` and the bounds when
    ``eps_A > 1 / max_a D_a`` (once per call; for dask-backed data once per affected frame,
    when the frames are computed). On a regular lattice the highest mode is the
    checkerboard (``k = pi/dx`` along every axis): ``lambda_max = max_k sum_b V_b W_ab
    (1 - cos k.x_ab)``, and the limit ``2 / lambda_max`` is 2.05 in 2D (24 neighbours;
    ``1 / max_a D_a = 1.40``) and 2.03 in 3D (55; 1.31), as measured by iterating a
    checkerboard and white noise
    (:data:`~flowstruct.gradients.smoothing.LATTICE_STABLE_EPS_A`,
    tests/flowstruct_tests/test_vgt_extremes.py). Disordered particles give lower limits:
    1.64 (2D) and 1.61 (3D) with summation densities, 0.93 and 0.87 with uniform random
    positions and ``m/rho = dx^d`` (clumps of particles with unchanged volumes).

    Parameters
    ----------
    A : xarray.DataArray
        A VGT from :func:`velocity_gradient` (dims ``(..., particle, i, j)``).
    ds : xarray.Dataset
        The history it was computed from (positions, densities, masses, kinds).
    eps_A : float
        Smoothing coefficient of eq. 28, ``>= 0`` (a negative coefficient is anti-diffusion,
        unstable at every step: refused with a ``ValueError``).
    iterations : int, default 1
        Passes of eq. 28, 0 to ``solver.core.limits.MAX_ITERATIONS``.
    backend : {"cpu", "cuda"}, default "cpu"
        Where the kernel sums and iterations run (see :func:`velocity_gradient`).

    Returns
    -------
    xarray.DataArray
        Same dims, coordinates (including ``vgt_valid``) and attributes as ``A``, with
        ``smoothing_eps_A`` and ``smoothing_iterations`` recorded in the attributes.

    Warns
    -----
    UserWarning
        If ``eps_A > 1 / max_a D_a`` (see *Stability*) and ``iterations > 0``.
    """
    eps = float(eps_A)
    if not (eps >= 0.0 and math.isfinite(eps)):
        raise ValueError(f"eps_A must be a finite number >= 0, got eps_A={eps_A!r}")
    if int(iterations) < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations!r}")
    from ..io.checks import check_iterations

    check_iterations(int(iterations))  # solver.core.limits.MAX_ITERATIONS, before any work
    _check_backend(backend)
    dim = A.sizes["i"]
    geometry = _geometry(ds.attrs, dim)
    p, s = schema.PARTICLE_DIM, schema.SPACE_DIM
    arrays = _whole_core_dims(A, ds.position, ds.density, ds.mass, ds.kind)
    lazy = any(a.chunks is not None for a in arrays)
    out, bound = xr.apply_ufunc(
        _per_frame(_frame_smooth, (3, 2, 1, 1, 1)), *arrays,
        input_core_dims=[[p, "i", "j"], [p, s], [p], [p], [p]],
        output_core_dims=[[p, "i", "j"], []],
        dask="parallelized",
        output_dtypes=[np.float64, np.float64],
        kwargs={"geometry": geometry, "eps": eps, "iterations": int(iterations),
                "warn_here": lazy, "backend": backend},
    )
    if not lazy and int(iterations) > 0:
        # One warning per call, with the tightest bound over the frames.
        _warn_unstable(eps, float(np.min(bound.values)) if bound.size else math.inf, dim)
    out = out.transpose(*A.dims).assign_coords(A.coords)
    out.name = A.name
    out.attrs = dict(A.attrs, smoothing_eps_A=eps, smoothing_iterations=int(iterations))
    return out
