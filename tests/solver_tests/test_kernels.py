"""Kernels: normalisation, support, gradient consistency, neighbour-count rule."""

import math

import numpy as np
import pytest
from scipy import integrate

from solver.core.kernels import KERNEL_IDS, KernelConstants, smoothing_length

KERNELS = sorted(KERNEL_IDS)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_integrates_to_one(kernel, dim):
    # Radial quadrature of W over its support: 2 pi r dr (2D), 4 pi r^2 dr (3D).
    # quad on the piecewise polynomial is accurate to ~1e-12; tolerance 1e-9.
    k = KernelConstants(kernel, h=0.37, dimension=dim)
    shell = (lambda r: 2 * math.pi * r) if dim == 2 else (lambda r: 4 * math.pi * r * r)
    total, _ = integrate.quad(lambda r: float(k.value(r)) * shell(r), 0, k.support,
                              points=[k.h], epsabs=1e-13)
    assert total == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_support_and_gradient(kernel):
    k = KernelConstants(kernel, h=0.5, dimension=3)
    r = np.linspace(0.0, 1.2 * k.support, 2001)
    w = k.value(r)
    dw = k.gradient_magnitude(r)
    assert np.all(w[r >= k.support] == 0.0) and np.all(dw[r >= k.support] == 0.0)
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
        KernelConstants("gaussian", 1.0, 3)
    with pytest.raises(ValueError, match="smoothing length"):
        KernelConstants("wendland_c2", 0.0, 3)


@pytest.mark.parametrize("kernel", KERNELS)
def test_gradient_over_q_matches_gradient(kernel):
    # f'(q)/q (the VGT sums' division-free form) equals f'(q) divided by q to round-off on
    # (0, 2], vanishes outside the support, and is finite at q = 0 (its limit there).
    from solver.core.kernels import kernel_shape_dq, kernel_shape_dq_over_q

    kid = KERNEL_IDS[kernel]
    q = np.linspace(1e-6, 2.5, 5001)
    over_q = np.array([kernel_shape_dq_over_q(kid, x) for x in q])
    expected = np.array([kernel_shape_dq(kid, x) / x for x in q])
    assert np.allclose(over_q, expected, rtol=1e-12, atol=1e-12)
    assert np.all(over_q[q >= 2.0] == 0.0)
    at_zero = kernel_shape_dq_over_q(kid, 0.0)
    assert math.isfinite(at_zero)
    assert at_zero == pytest.approx(expected[0], rel=1e-5)


@pytest.mark.parametrize("kernel", KERNELS)
def test_value_and_slope_is_the_shape_and_its_gradient_over_q(kernel):
    # The force pass's one evaluation (kernel_value_and_slope) gives the separate
    # functions' f(q) and f'(q)/q on [0, 2.5] to round-off (a product taken in another
    # order: a unit in the last place, 2.2e-16 relative), and 0 for both outside the
    # support (the branch-free Wendland form takes max(1 - q/2, 0) there).
    from solver.core.kernels import kernel_shape, kernel_shape_dq_over_q, kernel_value_and_slope

    kid = KERNEL_IDS[kernel]
    q = np.linspace(0.0, 2.5, 2501)
    both = np.array([kernel_value_and_slope(kid, x) for x in q])
    np.testing.assert_allclose(both[:, 0], [kernel_shape(kid, x) for x in q],
                               rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(both[:, 1], [kernel_shape_dq_over_q(kid, x) for x in q],
                               rtol=1e-15, atol=0.0)
    assert np.all(both[q >= 2.0] == 0.0) and np.all(both[q < 1.999, 0] > 0.0)
