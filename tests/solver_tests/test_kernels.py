"""Kernels: normalisation, support, gradient consistency, neighbour-count rule, and every
kernel against PySPH 1.0b2's own values and gradients (tests/data/pysph_kernels.json)."""

import json
import math
import pathlib

import numpy as np
import pytest
from scipy import integrate

from solver.core.kernels import (
    KERNEL_IDS,
    RADIUS_SCALE,
    SOLVER_KERNELS,
    SUPPORT,
    KernelConstants,
    shape_id,
    smoothing_length,
)

KERNELS = sorted(KERNEL_IDS)
SHAPES = [(kernel, dim) for kernel in KERNELS for dim in (2, 3)]
PYSPH_TABLE = pathlib.Path(__file__).parents[1] / "data" / "pysph_kernels.json"

#: PySPH 1.0b2 kernel class -> ours (flowstruct.readers.PYSPH_KERNELS says the same).
PYSPH_NAMES = {"CubicSpline": "cubic_spline", "WendlandQuintic": "wendland_c2",
               "WendlandQuinticC4": "wendland_c4", "WendlandQuinticC6": "wendland_c6",
               "QuinticSpline": "quintic_spline", "Gaussian": "gaussian",
               "SuperGaussian": "super_gaussian"}

#: What W integrates to over its support: one, except for PySPH's Gaussians, normalised
#: over all space and cut at q = 3 (closed forms: the integrals of exp(-q^2) q^(d-1) and
#: of q^(d+1) exp(-q^2) from 0 to 3).
E9 = math.exp(-9.0)
TRUNCATED_MASS = {("gaussian", 2): 1.0 - E9,
                  ("gaussian", 3): math.erf(3.0) - 6.0 * E9 / math.sqrt(math.pi),
                  ("super_gaussian", 2): 1.0 + 8.0 * E9,
                  ("super_gaussian", 3): math.erf(3.0) + 48.0 * E9 / math.sqrt(math.pi)}


@pytest.mark.parametrize("kernel,dim", SHAPES)
def test_kernel_integrates_to_one(kernel, dim):
    # Radial quadrature of W over its support: 2 pi r dr (2D), 4 pi r^2 dr (3D), split at
    # the knots q = 1, 2. quad is accurate to ~1e-12 on these smooth pieces; tolerance 1e-9.
    k = KernelConstants(kernel, h=0.37, dimension=dim)
    shell = (lambda r: 2 * math.pi * r) if dim == 2 else (lambda r: 4 * math.pi * r * r)
    knots = [q * k.h for q in (1.0, 2.0) if q * k.h < k.support]
    total, _ = integrate.quad(lambda r: float(k.value(r)) * shell(r), 0, k.support,
                              points=knots, epsabs=1e-13, limit=200)
    assert total == pytest.approx(TRUNCATED_MASS.get((kernel, dim), 1.0), abs=1e-9)


@pytest.mark.parametrize("kernel,dim", SHAPES)
def test_kernel_support_and_gradient(kernel, dim):
    k = KernelConstants(kernel, h=0.5, dimension=dim)
    assert k.support == RADIUS_SCALE[kernel] * k.h
    r = np.linspace(0.0, 1.2 * k.support, 2001)
    w = k.value(r)
    dw = k.gradient_magnitude(r)
    assert np.all(w[r >= k.support] == 0.0) and np.all(dw[r >= k.support] == 0.0)
    if kernel == "super_gaussian":
        # Monaghan's super-Gaussian changes sign at q^2 = 1 + d/2 (second-order accurate
        # by having a negative tail), and its slope there too (q^2 = 2 + d/2).
        q = r / k.h
        assert np.all(w[q * q < 1 + dim / 2 - 1e-9] > 0.0)
        assert np.all(w[(q * q > 1 + dim / 2 + 1e-9) & (r < k.support)] < 0.0)
        assert np.all(dw[q * q < 2 + dim / 2 - 1e-9] <= 0.0)
    else:
        assert np.all(w[r < k.support] > 0.0)
        assert np.all(dw <= 0.0)  # monotone decreasing
    # dW/dr against a central difference of W (smooth kernels: error O(dr^2)).
    rr = np.linspace(0.01, k.support - 0.01, 200)
    eps = 1e-6
    fd = (k.value(rr + eps) - k.value(rr - eps)) / (2 * eps)
    np.testing.assert_allclose(k.gradient_magnitude(rr), fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("dim,n", [(2, 18), (3, 55), (3, 80)])
def test_smoothing_length_gives_the_neighbour_count(dim, n):
    # Lattice points inside a ball of radius 2h around a random centre: the mean count is
    # exactly the ball volume / dx^d = n (the count at a lattice point itself fluctuates by
    # shell effects, e.g. 21 instead of 18 in 2D). 400 centres: standard error ~1%; 4% tol.
    dx = 0.1
    h = smoothing_length(dx, n, dim)
    m = math.ceil(2 * h / dx) + 2
    axes = [np.arange(-m, m + 1) * dx] * dim
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    centres = np.random.default_rng(0).uniform(0, dx, size=(400, dim))
    counts = [np.sum(np.linalg.norm(pts - c, axis=1) < 2 * h) for c in centres]
    assert np.mean(counts) == pytest.approx(n, rel=0.04)


def test_bad_kernel_and_h():
    with pytest.raises(ValueError, match="unknown kernel"):
        KernelConstants("m7_spline", 1.0, 3)
    with pytest.raises(ValueError, match="smoothing length"):
        KernelConstants("wendland_c2", 0.0, 3)


@pytest.mark.parametrize("kernel,dim", SHAPES)
def test_gradient_over_q_matches_gradient(kernel, dim):
    # f'(q)/q (the VGT sums' division-free form) times q equals f'(q) to round-off (1e-12
    # of max |f'|: the quintic spline's expanded form and its three brackets differ by the
    # brackets' cancellation, 405 eps) on (0, 1.25 x support], vanishes outside the
    # support, and is finite at q = 0, where it is the limit of f'(q)/q.
    from solver.core.kernels import kernel_shape_dq_any, kernel_shape_dq_over_q_any

    kid = shape_id(kernel, dim)
    q = np.linspace(1e-6, 1.25 * RADIUS_SCALE[kernel], 5001)
    over_q = np.array([kernel_shape_dq_over_q_any(kid, x) for x in q])
    dq = np.array([kernel_shape_dq_any(kid, x) for x in q])
    np.testing.assert_allclose(q * over_q, dq, rtol=1e-12, atol=1e-12 * np.abs(dq).max())
    assert np.all(over_q[q >= RADIUS_SCALE[kernel]] == 0.0)
    at_zero = kernel_shape_dq_over_q_any(kid, 0.0)
    assert math.isfinite(at_zero)
    assert at_zero == pytest.approx(over_q[0], rel=1e-5)


@pytest.mark.parametrize("kernel,dim", SHAPES)
def test_value_and_slope_is_the_shape_and_its_gradient_over_q(kernel, dim):
    # The force pass's one evaluation (kernel_value_and_slope) gives the separate
    # functions' f(q) and f'(q)/q on [0, 1.25 x support] to round-off (a product taken in
    # another order: a unit in the last place, 2.2e-16 relative), and 0 for both outside
    # the support (the branch-free Wendland form takes max(1 - q/2, 0) there).
    from solver.core import kernels as K

    kid = shape_id(kernel, dim)
    scale = RADIUS_SCALE[kernel]
    q = np.linspace(0.0, 1.25 * scale, 2501)
    both = np.array([K.kernel_value_and_slope_any(kid, x) for x in q])
    np.testing.assert_allclose(both[:, 0], [K.kernel_shape_any(kid, x) for x in q],
                               rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(both[:, 1], [K.kernel_shape_dq_over_q_any(kid, x) for x in q],
                               rtol=1e-15, atol=0.0)
    assert np.all(both[q >= scale] == 0.0)
    if kernel != "super_gaussian":  # negative beyond q^2 = 1 + d/2
        assert np.all(both[q < scale - 0.001, 0] > 0.0)


def _pysph_entries():
    table = json.loads(PYSPH_TABLE.read_text())
    return table, [(name, dim) for name in PYSPH_NAMES for dim in (2, 3)]


@pytest.mark.parametrize("pysph_name,dim", _pysph_entries()[1])
def test_every_kernel_is_pysphs(pysph_name, dim):
    """W, dW/dq and the gradient vector of each kernel, 2D and 3D, at h = 1 and 0.25 and
    q = 0, 0.02, ..., 3.3, against PySPH 1.0b2 evaluating its own kernel classes
    (tests/data/make_pysph_fixture.py kernels): equal to 1e-12 of the kernel's largest
    value (the two evaluate the same expressions, in another order in places: the
    differences are round-off, a few 1e-16). Checks PySPH's conventions too: its
    radius_scale is our support in h and its ``fac`` our sigma_d."""
    from solver.core.kernels import normalisation

    table = json.loads(PYSPH_TABLE.read_text())
    entry = table["kernels"][f"{pysph_name}_{dim}d"]
    ours = PYSPH_NAMES[pysph_name]
    assert RADIUS_SCALE[ours] == entry["radius_scale"]
    assert normalisation(ours, dim) == pytest.approx(entry["fac"], rel=1e-15)
    q = np.array(table["q"])
    direction = np.array(entry["direction"])[:dim]
    for h in table["h"]:
        rows = entry[f"h={h:g}"]
        k = KernelConstants(ours, h, dim)
        w, dwdq = np.array(rows["W"]), np.array(rows["dWdq"])
        grad = np.array(rows["grad"])[:, :dim]
        np.testing.assert_allclose(k.value(q * h), w, rtol=0, atol=1e-12 * np.abs(w).max())
        slope = h * k.gradient_magnitude(q * h)  # dW/dq = h dW/dr
        np.testing.assert_allclose(slope, dwdq, rtol=0, atol=1e-12 * np.abs(dwdq).max())
        ours_grad = k.gradient_magnitude(q * h)[:, None] * direction[None, :]
        np.testing.assert_allclose(ours_grad, grad, rtol=0, atol=1e-12 * np.abs(grad).max())
        assert np.all(w[q >= entry["radius_scale"]] == 0.0)  # the same support


def test_the_table_holds_every_pysph_kernel_and_the_solver_only_2h_ones():
    table, _ = _pysph_entries()
    assert sorted(table["kernels"]) == sorted(f"{n}_{d}d" for n in PYSPH_NAMES for d in (2, 3))
    assert sorted(PYSPH_NAMES.values()) == KERNELS
    # The solver's scenes keep their two kernels, both of the support its lists assume.
    assert SOLVER_KERNELS == ("wendland_c2", "cubic_spline")
    assert all(RADIUS_SCALE[k] == SUPPORT for k in SOLVER_KERNELS)
    # The existing ids are kept (compiled loops and cached code depend on them).
    assert KERNEL_IDS["wendland_c2"] == 0 and KERNEL_IDS["cubic_spline"] == 1


@pytest.mark.parametrize("kernel", ["wendland_c2", "cubic_spline"])
def test_the_solvers_two_kernel_forms_are_the_general_ones(kernel):
    # The solver's pair loops call kernel_shape, kernel_shape_dq, kernel_shape_dq_over_q and
    # kernel_value_and_slope (two kernels; their compiled code unchanged by the others);
    # for its kernels they return the *_any forms' numbers exactly.
    from solver.core import kernels as K

    kid = K.KERNEL_IDS[kernel]
    for x in np.linspace(0.0, 2.5, 1001):
        assert K.kernel_shape(kid, x) == K.kernel_shape_any(kid, x)
        assert K.kernel_shape_dq(kid, x) == K.kernel_shape_dq_any(kid, x)
        assert K.kernel_shape_dq_over_q(kid, x) == K.kernel_shape_dq_over_q_any(kid, x)
        assert K.kernel_value_and_slope(kid, x) == K.kernel_value_and_slope_any(kid, x)
