"""flowstruct.gradients.smoothing: eq. 28 on one frame against known answers: a uniform
tensor field is a fixed point, a linear one too where the support is symmetric, zero
iterations return the input bit for bit, and the stability bound is 1/max_a D_a."""

import numpy as np
import pytest

from _gradient_frames import DX, FIELDS, arrays, geometry, h_of, interior, lattice
from flowstruct.gradients import search, smoothing
from solver.core.kernels import KernelConstants


def _smooth(A, x, eps=0.5, iterations=1, kind=None):
    position, _, density, mass, kind = arrays(x, np.eye(x.shape[1]), kind)
    return smoothing._frame_smooth(A, position, density, mass, kind,
                                   geometry=geometry(x.shape[1]), eps=eps,
                                   iterations=iterations)


@pytest.mark.parametrize("dim,side", [(2, 12), (3, 7)])
def test_uniform_field_is_a_fixed_point(dim, side):
    x = lattice(dim, side, jitter=0.25)
    G = np.asarray(FIELDS[dim]["rotation"])
    A = np.broadcast_to(G, (len(x), dim, dim)).copy()
    out, bound = _smooth(A, x, iterations=3)
    np.testing.assert_allclose(out, A, rtol=0, atol=1e-14)
    assert np.isfinite(bound) and bound > 0


def test_linear_field_on_a_regular_lattice_interior():
    """On an unjittered lattice the support is symmetric, so sum_b V_b W_ab (A_b - A_a)
    vanishes for A linear in x: eq. 28 leaves the interior unchanged."""
    x = lattice(2, 16, shuffle=True)
    A = np.einsum("n,ij->nij", x[:, 0] - 2 * x[:, 1], np.asarray(FIELDS[2]["strain"]))
    out, _ = _smooth(A, x, eps=1.0)
    core = interior(x, h_of(2))
    np.testing.assert_allclose(out[core], A[core], rtol=0, atol=1e-13)
    assert np.abs(out[~core] - A[~core]).max() > 1e-4  # the truncated edge does move


def test_zero_iterations_and_jacobi_steps():
    x = lattice(3, 6, jitter=0.3)
    A = np.random.default_rng(2).normal(size=(len(x), 3, 3))
    same, bound = _smooth(A, x, iterations=0)
    np.testing.assert_array_equal(same, A)
    assert bound == np.inf  # no iteration, no bound
    once, _ = _smooth(A, x, iterations=1)
    twice, _ = _smooth(once, x, iterations=1)
    np.testing.assert_array_equal(_smooth(A, x, iterations=2)[0], twice)


def test_bound_is_one_over_the_largest_kernel_sum():
    x = lattice(2, 10, jitter=0.3, seed=4)
    A = np.zeros((len(x), 2, 2))
    _, bound = _smooth(A, x)
    k = KernelConstants("wendland_c2", h_of(2), 2)
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    w = np.where(r > 0, k.value(r), 0.0) * DX**2  # V_b W_ab, b != a
    assert bound == pytest.approx(1.0 / w.sum(axis=1).max(), rel=1e-12)


def test_nan_and_wall_tensors_do_not_spread():
    x = lattice(2, 12, jitter=0.2)
    kind = np.zeros(len(x), np.int8)
    kind[:5] = 1  # walls carry NaN tensors
    A = np.ones((len(x), 2, 2))
    A[:5] = np.nan
    A[7, 1, 1] = np.nan
    out, _ = _smooth(A, x, kind=kind)
    assert np.isnan(out[:5]).all() and np.isnan(out[7, 1, 1])
    rest = np.ones(len(x), bool)
    rest[[0, 1, 2, 3, 4, 7]] = False
    np.testing.assert_allclose(out[rest], 1.0, rtol=0, atol=1e-14)
    search.NEIGHBOUR_CACHE.clear()
