"""solver.core.linalg: the 2x2 / 3x3 algebra of the SPH operators against numpy.

Tolerances: 1e-12 relative to the matrix's norm for the closed forms on well-conditioned
random matrices (condition number below 1e2, so round-off stays near 1e-14).
"""

import numpy as np
import pytest

from solver.core import linalg

RTOL = 1e-12


def random_spd(rng, dim):
    """A symmetric positive definite matrix with eigenvalues in [0.1, 2], as the 6-tuple and
    as a 3x3 array (2D: the identity in z, the layout of linalg)."""
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    full = np.eye(3)
    full[:dim, :dim] = q @ np.diag(rng.uniform(0.1, 2.0, dim)) @ q.T
    return to_sym(full, dim), full


def to_sym(full, dim):
    s = (full[0, 0], full[0, 1], full[0, 2], full[1, 1], full[1, 2], full[2, 2])
    return s if dim == 3 else (s[0], s[1], 0.0, s[3], 0.0, 1.0)


def from_sym(s):
    return np.array([[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]])


@pytest.mark.parametrize("dim", [2, 3])
def test_symmetric_det_trace_inverse_match_numpy(dim):
    rng = np.random.default_rng(dim)
    for _ in range(20):
        s, full = random_spd(rng, dim)
        block = full[:dim, :dim]
        det = linalg.sym_det(s, dim)
        assert det == pytest.approx(np.linalg.det(block), rel=RTOL)
        assert linalg.sym_trace(s, dim) == pytest.approx(np.trace(block), rel=RTOL)
        inverse = from_sym(linalg.sym_inverse(s, det, dim))
        expected = np.eye(3)
        expected[:dim, :dim] = np.linalg.inv(block)
        np.testing.assert_allclose(inverse, expected, rtol=0, atol=RTOL * np.abs(expected).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_smallest_eigenvalue_matches_numpy(dim):
    rng = np.random.default_rng(10 + dim)
    for _ in range(20):
        s, full = random_spd(rng, dim)
        expected = np.linalg.eigvalsh(full[:dim, :dim]).min()
        assert linalg.sym_smallest_eigenvalue(s, dim) == pytest.approx(expected, abs=1e-12)
    # a diagonal 3x3 takes the branch without off-diagonal terms
    assert linalg.sym_smallest_eigenvalue((3.0, 0.0, 0.0, 0.5, 0.0, 2.0), 3) == 0.5


def test_products_and_outer_update():
    rng = np.random.default_rng(3)
    s, full = random_spd(rng, 3)
    w = rng.normal(size=3)
    np.testing.assert_allclose(linalg.sym_times_vector(s, *w), full @ w, rtol=RTOL)
    t = rng.normal(size=(3, 3))
    np.testing.assert_allclose(np.reshape(linalg.mat_times_sym(tuple(t.ravel()), s, 3), (3, 3)),
                               t @ full, rtol=RTOL, atol=RTOL)
    t2 = np.zeros((3, 3))
    t2[:2, :2] = t[:2, :2]
    s2, full2 = random_spd(rng, 2)
    expected = np.zeros((3, 3))
    expected[:2, :2] = t[:2, :2] @ full2[:2, :2]
    np.testing.assert_allclose(np.reshape(linalg.mat_times_sym(tuple(t2.ravel()), s2, 2),
                                          (3, 3)), expected, rtol=RTOL, atol=RTOL)
    g, d = 0.7, rng.normal(size=3)
    np.testing.assert_allclose(from_sym(linalg.sym_add_outer(s, g, *d)),
                               full + g * np.outer(d, d), rtol=RTOL)


@pytest.mark.parametrize("dim", [2, 3])
def test_general_det_trace_and_trace_of_square(dim):
    rng = np.random.default_rng(20 + dim)
    t = np.zeros((3, 3))
    t[:dim, :dim] = rng.normal(size=(dim, dim))
    flat = tuple(t.ravel())
    block = t[:dim, :dim]
    assert linalg.mat_det(flat, dim) == pytest.approx(np.linalg.det(block), rel=RTOL)
    assert linalg.mat_trace(flat, dim) == pytest.approx(np.trace(block), rel=RTOL)
    assert linalg.mat_trace_of_square(flat, dim) == pytest.approx(np.trace(block @ block),
                                                                  rel=RTOL)


def test_identity_and_store_load_round_trip():
    c = np.full((2, 3, 3), np.nan)
    s = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    linalg.sym_store(c, 1, s)
    assert linalg.sym_load(c, 1) == s
    np.testing.assert_array_equal(c[1], c[1].T)
    linalg.sym_store(c, 0, linalg.sym_identity())
    np.testing.assert_array_equal(c[0], np.eye(3))
