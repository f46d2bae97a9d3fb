"""Vortex-identification criteria computed from the velocity gradient tensor.

Every function takes a VGT ``A`` with dims ``(..., i, j)``, ``A[i, j] = d v_i / d x_j``
(e.g. from :func:`flowstruct.velocity_gradient`, raw or normalised), and returns a
:class:`xarray.DataArray` with the other dims of ``A`` and its other coordinates (so the
``vgt_valid`` flag travels with the result), with ``units`` and ``long_name`` attributes.
``A`` may be numpy- or dask-backed; dask inputs stay lazy (xarray arithmetic, and
:func:`xarray.apply_ufunc` with ``dask="parallelized"`` for the eigenvalues of
:func:`lambda2`). NaN tensors (non-fluid or absent particles) give NaN.

The decomposition used throughout is ``S = (A + A^T)/2`` (strain rate) and
``W = (A - A^T)/2`` (rotation rate), eq. 2 of the seed paper; ``|X|^2 = X_ij X_ij`` is the
squared Frobenius norm.

=====================  ========  =========================================================
function               2D / 3D   vortex where
=====================  ========  =========================================================
:func:`vorticity`      both      (a vector in 3D, the scalar ``omega_z`` in 2D)
:func:`q_criterion`    both      ``Q > 0``
:func:`lambda2`        both      ``lambda2 < 0``
:func:`swirling_strength`  both  ``lambda_ci > 0``
:func:`okubo_weiss`    2D only   ``W < 0``
=====================  ========  =========================================================

References
----------
Hunt, J. C. R., Wray, A. A. & Moin, P. (1988). Eddies, streams, and convergence zones in
turbulent flows. Center for Turbulence Research, Report CTR-S88, 193-208.

Jeong, J. & Hussain, F. (1995). On the identification of a vortex. J. Fluid Mech. 285,
69-94.

Zhou, J., Adrian, R. J., Balachandar, S. & Kendall, T. M. (1999). Mechanisms for generating
coherent packets of hairpin vortices in channel flow. J. Fluid Mech. 387, 353-396.

Okubo, A. (1970). Horizontal dispersion of floatable particles in the vicinity of velocity
singularities such as convergences. Deep-Sea Res. 17, 445-454.

Weiss, J. (1991). The dynamics of enstrophy transfer in two-dimensional hydrodynamics.
Physica D 48, 273-294.
"""

from __future__ import annotations

import inspect

import numpy as np
import xarray as xr

from .invariants import invariants
from ..api import public

_SHARED_SECTIONS = """
Parameters
----------
A : xarray.DataArray
    {vgt}

Returns
-------
xarray.DataArray
    {returns}
"""


def _takes_vgt(returns, *, vgt="VGT with dims ``(..., i, j)``, ``i`` and ``j`` of size 2 or 3.",
               raises=None):
    """Give a criterion the numpydoc sections every criterion shares (its one argument, the
    VGT ``A``, and its DataArray result), written here once."""
    def document(criterion):
        text = _SHARED_SECTIONS.format(vgt=vgt, returns=returns)
        if raises:
            text += f"\nRaises\n------\nValueError\n    {raises}\n"
        if criterion.__doc__ is not None:  # None under python -OO
            criterion.__doc__ = inspect.cleandoc(criterion.__doc__) + "\n" + text
        return criterion
    return document


def _dimension(A):
    d = A.sizes.get("i")
    if d not in (2, 3) or A.sizes.get("j") != d:
        raise ValueError(f"A must have dims i, j of equal size 2 or 3, got {dict(A.sizes)}")
    return d


def _units(A, power):
    """Units of a quantity of degree ``power`` in ``A`` (as :func:`flowstruct.invariants`
    does: ``s-1`` tensors give ``s-power``; a normalised tensor, units ``1``, gives ``1``)."""
    unit = A.attrs.get("units", "s-1")
    if unit == "s-1":
        return f"s-{power}"
    if unit == "1":
        return "1"
    return f"({unit})^{power}"


def _c(A, i, j):
    return A.isel(i=i, j=j, drop=True)


def _named(da, name, long_name, units, **attrs):
    da = da.rename(name)
    da.attrs = {"long_name": long_name, "units": units, **attrs}
    return da


@public(accessor="tensor", fields=("vorticity",))
@_takes_vgt("``vorticity``; dims of ``A`` without ``i``, ``j`` (plus ``space`` in 3D); "
            "units ``s-1`` for a VGT in ``s-1``.")
def vorticity(A):
    """Vorticity ``omega = curl v`` from the VGT.

    3D: ``omega_k = epsilon_kji A_ij``, i.e.::

        omega_x = dw/dy - dv/dz = A[z, y] - A[y, z]
        omega_y = du/dz - dw/dx = A[x, z] - A[z, x]
        omega_z = dv/dx - du/dy = A[y, x] - A[x, y]

    returned as a vector along a new dim ``space``, labelled like ``A``'s ``i`` (``"x"``,
    ``"y"``, ``"z"``). ``space`` is the dim :func:`flowstruct.open_history` gives the
    ``velocity``, so vorticity lines up with it without renaming, e.g. the helicity density
    is ``(ds.velocity * vorticity(A)).sum("space")``.

    2D: the only nonzero component, the scalar ``omega_z = dv/dx - du/dy = A[y, x] - A[x, y]``
    (no ``space`` dim). Its sign is positive for counter-clockwise rotation: solid rotation at
    angular velocity ``w``, ``A = [[0, -w], [w, 0]]``, has ``omega_z = 2 w``.
    """
    d = _dimension(A)
    if d == 2:
        return _named(_c(A, 1, 0) - _c(A, 0, 1), "vorticity",
                      "vorticity omega_z = dv/dx - du/dy", _units(A, 1))
    components = [_c(A, 2, 1) - _c(A, 1, 2),
                  _c(A, 0, 2) - _c(A, 2, 0),
                  _c(A, 1, 0) - _c(A, 0, 1)]
    labels = A["i"].values if "i" in A.coords else np.array(["x", "y", "z"])
    omega = xr.concat(components, dim="space").assign_coords(space=("space", labels))
    # The new dim last, like velocity's (particle, space).
    omega = omega.transpose(*[d_ for d_ in omega.dims if d_ != "space"], "space")
    return _named(omega, "vorticity", "vorticity vector curl v", _units(A, 1))


@public(accessor="tensor")
@_takes_vgt("``q_criterion`` in ``s-2`` (for ``A`` in ``s-1``).")
def q_criterion(A):
    """Hunt, Wray & Moin's (1988) Q criterion, ``Q = (|W|^2 - |S|^2) / 2``.

    The excess of rotation rate over strain rate: a vortex is a region with ``Q > 0``
    (Hunt et al. add a pressure-minimum condition, not applied here). ``Q = 0`` is the
    borderline of simple shear, where rotation and strain balance.

    This is the incompressible form, computed as it is defined, from ``S`` and ``W``; since
    ``tr(A A) = |S|^2 - |W|^2`` it equals ``-tr(A A) / 2``, the second invariant of
    :func:`flowstruct.invariants` with ``compressible=False``. For a compressible
    (weakly compressible SPH) field it differs from the compressible invariant
    ``Q = (P^2 - tr(A A)) / 2`` (eq. 18) by ``P^2 / 2 = (tr A)^2 / 2``: Q as a vortex
    criterion is the kinematic balance of ``|W|`` and ``|S|`` (``S`` including its
    isotropic part), not the cubic's coefficient. Valid in 2D and 3D.
    """
    d = _dimension(A)
    sym = 0.0
    anti = 0.0
    for i in range(d):
        for j in range(d):
            a_ij, a_ji = _c(A, i, j), _c(A, j, i)
            sym = sym + (0.5 * (a_ij + a_ji)) ** 2
            anti = anti + (0.5 * (a_ij - a_ji)) ** 2
    return _named(0.5 * (anti - sym), "q_criterion",
                  "Q criterion (|W|^2 - |S|^2)/2 (Hunt, Wray & Moin 1988)", _units(A, 2))


def _lambda2_kernel(a):
    """Middle (3D) or larger (2D) eigenvalue of ``S^2 + W^2`` for stacked ``(..., d, d)``."""
    a = np.asarray(a, dtype=np.float64)
    finite = np.all(np.isfinite(a), axis=(-2, -1))
    # LAPACK does not accept NaN input: give it zeros there and put NaN back after.
    a = np.where(finite[..., None, None], a, 0.0)
    aa = a @ a
    # S^2 + W^2 = ((A + A^T)^2 + (A - A^T)^2) / 4 = (A A + (A A)^T) / 2: symmetric.
    b = 0.5 * (aa + np.swapaxes(aa, -1, -2))
    eig = np.linalg.eigvalsh(b)  # ascending
    out = eig[..., 1] if a.shape[-1] == 3 else eig[..., -1]
    return np.where(finite, out, np.nan)


@public(accessor="tensor")
@_takes_vgt("``lambda2`` in ``s-2`` (for ``A`` in ``s-1``).")
def lambda2(A):
    """Jeong & Hussain's (1995) lambda2: the middle eigenvalue of ``S^2 + W^2``.

    ``S^2 + W^2`` is the part of the strain-rate transport equation's Hessian of pressure
    that survives once unsteady straining and viscous effects are dropped; a vortex core is
    a region where it has two negative eigenvalues, i.e. where its middle eigenvalue
    ``lambda2 < 0`` (eigenvalues ordered ``lambda1 >= lambda2 >= lambda3``).

    2D: a planar field embedded in 3D (no ``z`` velocity, no ``z`` derivatives) gives
    ``S^2 + W^2`` the in-plane 2 x 2 block and a zero ``z`` eigenvalue. "Two negative
    eigenvalues" then means both in-plane eigenvalues negative, so in 2D this returns the
    **larger** eigenvalue of the 2 x 2 ``S^2 + W^2``: ``lambda2 < 0`` marks exactly the
    regions the 3D criterion marks for the embedded field. For a divergence-free 2D field
    both eigenvalues equal ``-Q`` (:func:`q_criterion`), so the two criteria coincide there.

    Eigenvalues come from :func:`numpy.linalg.eigvalsh` (``S^2 + W^2`` is symmetric), via
    :func:`xarray.apply_ufunc` with ``dask="parallelized"``.
    """
    d = _dimension(A)
    if A.chunks is not None:
        A = A.chunk({"i": -1, "j": -1})  # parallelized core dims must be whole chunks
    out = xr.apply_ufunc(_lambda2_kernel, A, input_core_dims=[["i", "j"]],
                         dask="parallelized", output_dtypes=[np.float64])
    text = "middle" if d == 3 else "larger (2D)"
    return _named(out, "lambda2",
                  f"lambda2, {text} eigenvalue of S^2 + W^2 (Jeong & Hussain 1995)",
                  _units(A, 2))


@public(accessor="tensor")
@_takes_vgt("``swirling_strength`` (``>= 0``) in ``s-1`` (for ``A`` in ``s-1``).")
def swirling_strength(A):
    """Swirling strength ``lambda_ci`` (Zhou et al. 1999).

    The imaginary part of the complex-conjugate eigenvalue pair ``lambda_cr +- i lambda_ci``
    of ``A`` (taken positive), where there is one, and 0 where all eigenvalues are real.
    ``2 pi / lambda_ci`` is the period of the local swirling motion; solid rotation at
    angular velocity ``w`` has ``lambda_ci = w``. The full ``A`` is used, compressible part
    included.

    Computed in closed form from the invariants of :func:`flowstruct.invariants` (so it is
    positive exactly where that Delta says "complex pair", consistently with
    :func:`flowstruct.classify_flow`):

    * 3D: the characteristic cubic ``l^3 + P l^2 + Q l + R = 0`` (eq. 4) becomes
      ``t^3 + p t + q = 0`` with ``l = t - P/3``, whose discriminant ``(q/2)^2 + (p/3)^3`` is
      Delta (eq. 20). For ``Delta > 0`` Cardano's roots give
      ``lambda_ci = (sqrt 3 / 2) |u - v|`` with ``u^3, v^3 = -q/2 -+ sqrt Delta``. For
      round-off, ``u`` is the cube root whose argument does not cancel
      (``|q/2| + sqrt Delta`` in size), ``v = -p / (3 u)``, and
      ``|u - v| = 2 sqrt(Delta) / (u^2 + u v + v^2)`` (as ``u^3 - v^3 = +-2 sqrt Delta``):
      no difference of nearly equal numbers is formed, whatever the sizes of p and q.
    * 2D: ``l^2 + P l + Q = 0`` (eq. 3) with discriminant ``Delta = P^2 - 4 Q`` (eq. 8), so
      ``lambda_ci = sqrt(-Delta) / 2`` where ``Delta < 0``.
    """
    d = _dimension(A)
    inv = invariants(A, compressible=True)
    delta = inv["Delta"]
    if d == 2:
        complex_pair = delta < 0
        lci = 0.5 * np.sqrt(xr.where(complex_pair, -delta, 0.0))
    else:
        P, Q, R = inv["P"], inv["Q"], inv["R"]
        p = Q - P * P / 3.0  # the depressed cubic t^3 + p t + q = 0
        half_q = P ** 3 / 27.0 - P * Q / 6.0 + R / 2.0
        complex_pair = delta > 0
        root = np.sqrt(xr.where(complex_pair, delta, 0.0))
        # The cube root whose argument is |q/2| + sqrt(Delta) in size (no cancellation);
        # the other one from u v = -p/3, not from its own cancelling cbrt argument.
        u = np.cbrt(-half_q - xr.where(half_q >= 0, root, -root))
        u_safe = xr.where(complex_pair, u, 1.0)  # |u| >= Delta^(1/6) > 0 on a complex pair
        v = -p / (3.0 * u_safe)
        denominator = u_safe * u_safe + u_safe * v + v * v
        # u^3 - v^3 = +-2 sqrt(Delta), so |u - v| = 2 sqrt(Delta) / (u^2 + u v + v^2).
        lci = np.sqrt(3.0) * root / denominator
    lci = xr.where(complex_pair, lci, 0.0).where(delta.notnull())
    return _named(lci, "swirling_strength",
                  "swirling strength lambda_ci, imaginary part of the complex eigenvalue "
                  "pair of A (Zhou et al. 1999)", _units(A, 1))


@public(accessor="tensor")
@_takes_vgt("``okubo_weiss`` in ``s-2`` (for ``A`` in ``s-1``).",
            vgt="2D VGT with dims ``(..., i, j)``, ``i`` and ``j`` of size 2.",
            raises="If ``A`` is 3D.")
def okubo_weiss(A):
    """The Okubo-Weiss parameter ``W = s_n^2 + s_s^2 - omega^2`` of a 2D flow.

    With the normal strain ``s_n = du/dx - dv/dy``, the shear strain
    ``s_s = dv/dx + du/dy`` and the vorticity ``omega = dv/dx - du/dy`` (Okubo 1970,
    Weiss 1991). **Sign convention** (Weiss's): ``W < 0`` where rotation dominates (elliptic
    region, vortex cores; solid rotation at angular velocity ``w`` gives ``-4 w^2``),
    ``W > 0`` where strain dominates (hyperbolic region; pure strain ``diag(s, -s)`` gives
    ``4 s^2``). For a divergence-free field ``W = -4 det A``, which is the 2D ``Delta`` of
    :func:`flowstruct.invariants` with ``compressible=False``.

    Only the 2D form is defined: the parameter comes from the 2D vorticity equation and its
    3D extensions are not unique, so a 3D tensor is refused rather than silently reduced.
    To apply it to a plane of a 3D field, select that plane's components explicitly, e.g.
    ``okubo_weiss(A.isel(i=[0, 1], j=[0, 1]))`` for the x-y plane.
    """
    d = _dimension(A)
    if d != 2:
        raise ValueError(
            "okubo_weiss is defined for 2D tensors only (i, j of size 2); for one plane of a "
            "3D field select its components, e.g. okubo_weiss(A.isel(i=[0, 1], j=[0, 1]))")
    s_n = _c(A, 0, 0) - _c(A, 1, 1)
    s_s = _c(A, 1, 0) + _c(A, 0, 1)
    omega = _c(A, 1, 0) - _c(A, 0, 1)
    return _named(s_n ** 2 + s_s ** 2 - omega ** 2, "okubo_weiss",
                  "Okubo-Weiss parameter s_n^2 + s_s^2 - omega^2 (< 0: rotation dominated)",
                  _units(A, 2))
