"""flowstruct.gradients.vgt_loops: the per-particle bodies shared by the CPU and CUDA pair
loops, called here one particle at a time against hand-computed answers."""

import numpy as np
import pytest

from flowstruct.gradients import vgt_loops as L


def test_store_tensor_moment_and_nan():
    out3 = np.zeros((2, 3, 3))
    L.vgt_store_tensor(out3, 1, tuple(float(k) for k in range(9)))
    np.testing.assert_array_equal(out3[1], np.arange(9.0).reshape(3, 3))
    out2 = np.zeros((1, 2, 2))
    L.vgt_store_tensor(out2, 0, tuple(float(k) for k in range(9)))
    np.testing.assert_array_equal(out2[0], [[0, 1], [3, 4]])  # upper-left 2x2
    L.vgt_store_moment(out3, 0, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    np.testing.assert_array_equal(out3[0], [[1, 2, 3], [2, 4, 5], [3, 5, 6]])
    L.vgt_store_nan(out3, 0)
    assert np.isnan(out3[0]).all() and np.isfinite(out3[1]).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_contractions_against_numpy(dim):
    A = np.random.default_rng(dim).normal(size=(4, dim, dim))
    for a in range(4):
        tr, tr2, det = L.vgt_contractions(A, a, 0.0)
        assert tr == pytest.approx(np.trace(A[a]), abs=1e-14)
        assert tr2 == pytest.approx(np.trace(A[a] @ A[a]), abs=1e-13)
        assert det == pytest.approx(np.linalg.det(A[a]), abs=1e-13)


def test_finite_and_usable():
    A = np.zeros((3, 3, 3))
    A[1, 2, 2] = np.nan  # a NaN in the last component counts too
    kind = np.array([0, 0, 1], np.int8)
    assert [L.vgt_finite_tensor(A, a) for a in range(3)] == [True, False, True]
    assert [L.vgt_usable(A, kind, a) for a in range(3)] == [True, False, False]  # wall


def test_neighbour_is_unsigned_on_the_cpu():
    index = np.array([[4, 7, 0]], np.int32)
    b = L.vgt_neighbour(index, 0, 1)
    assert b == 7 and isinstance(b, int)
    assert L._vgt_neighbour_cuda(index, 0, 1) == 7  # the device reads it as stored
