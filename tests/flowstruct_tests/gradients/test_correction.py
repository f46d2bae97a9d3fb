"""flowstruct.gradients.correction: the first-order correction A = A_sph M^-1 and the
solver's validity rule det M > 0.1 (tr M / d)^d, on moment matrices with known answers."""

import math

import numpy as np
import pytest

from flowstruct.gradients.correction import _correct
from flowstruct.gradients.gradient import GradientSettings

RULE = GradientSettings(True, True, math.inf, 0.0)  # the rule alone, corrected


def _frame(G, moments, kind=None):
    """Eq. 27 sums ``A_sph = G M`` (exactly what eq. 27 gives for ``v = G x``)."""
    moments = np.asarray(moments, float)
    sph = np.einsum("ik,nkj->nij", np.asarray(G, float), moments)
    kind = np.zeros(len(moments), np.int8) if kind is None else np.asarray(kind, np.int8)
    return sph, moments, kind


@pytest.mark.parametrize("dim", [2, 3])
def test_recovers_rotation_and_strain(dim):
    rng = np.random.default_rng(dim)
    G_rot = np.array([[0, -1.3, 0.5], [1.3, 0, -0.2], [-0.5, 0.2, 0]])[:dim, :dim]
    G_str = np.diag([0.7, -0.3, -0.4])[:dim, :dim]
    # Well-shaped supports: M = I + a small symmetric perturbation.
    P = rng.normal(scale=0.1, size=(6, dim, dim))
    M = np.eye(dim) + 0.5 * (P + P.transpose(0, 2, 1))
    for G in (G_rot, G_str):
        sph, moment, kind = _frame(G, M)
        A, valid = _correct(sph, moment, kind, RULE)
        assert valid.all()
        np.testing.assert_allclose(A, np.broadcast_to(G, A.shape), rtol=0, atol=1e-14)


def test_rule_and_fallback():
    # 2D eigenvalue ratios 30 (passes: det/(tr/2)^2 = 0.124) and 40 (fails: 0.095).
    M = np.array([np.diag([1.0, 1 / 30]), np.diag([1.0, 1 / 40]), np.zeros((2, 2)),
                  np.eye(2), np.eye(2)])
    G = np.array([[0.7, 0.0], [0.0, -0.7]])
    sph, moment, _ = _frame(G, M)
    sph[4, 0, 0] = np.nan  # a NaN eq. 27 sum is never valid
    kind = np.array([0, 0, 0, 1, 0], np.int8)  # particle 3 is a wall
    A, valid = _correct(sph, moment, kind, RULE)
    assert valid.tolist() == [True, False, False, False, False]
    np.testing.assert_allclose(A[0], G, rtol=0, atol=1e-14)
    # Where invalid, eq. 27 is kept unchanged, bit for bit.
    np.testing.assert_array_equal(A[1:4], sph[1:4])


def test_sph_method_flags_without_correcting():
    M = np.array([np.eye(3) * 2.0])
    sph, moment, kind = _frame(np.eye(3), M)
    A, valid = _correct(sph, moment, kind, RULE._replace(corrected=False))
    assert valid.all()
    np.testing.assert_array_equal(A, sph)  # eq. 27 as written


def test_deprecated_limits_on_top_of_the_rule():
    M = np.array([np.eye(2) * 1e-3, np.diag([1.0, 0.2])])  # det 1e-6 and 0.2
    sph, moment, kind = _frame(np.eye(2), M)
    _, valid = _correct(sph, moment, kind, RULE._replace(min_determinant=1e-5))
    assert valid.tolist() == [False, True]
    # Frobenius condition numbers: 2 and 5.2 (|M| |M^-1| = sqrt(1.04) sqrt(26)).
    _, valid = _correct(sph, moment, kind, RULE._replace(max_condition=3.0))
    assert valid.tolist() == [True, False]
