"""flowstruct.io.readers._bi4_scatter: the compiled scatters of one DualSPHysics part into
the Dataset's rows by Idp, against numpy's fancy indexing and Tait's equation (eq. 25)."""

import numpy as np
import pytest

from flowstruct.io.readers._bi4_scatter import mark_rows, scatter_rows, scatter_tait

ROWS = np.array([4, 0, 2, 1], dtype=np.int64)  # cell order, not id order


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_rows_are_written_whole_and_axes_picked(dtype):
    values = np.arange(12, dtype=dtype).reshape(4, 3) + 0.5
    out = np.full((5, 2), np.nan)
    # 2D DualSPHysics runs keep x and z: axes (0, 2).
    scatter_rows(out, ROWS, values, np.array([0, 2], dtype=np.int64))
    expected = np.full((5, 2), np.nan)
    expected[ROWS] = values[:, [0, 2]]
    np.testing.assert_array_equal(out, expected)  # row 3 untouched: NaN


def test_pressure_is_taits_of_the_density():
    b, gamma, rho0 = 2.0e5, 7.0, 1000.0
    rhop = np.array([1000.0, 1010.0, 990.0, 1000.5], dtype=np.float32)
    out = np.zeros(5)
    scatter_tait(out, ROWS, rhop, (b, gamma, rho0))
    expected = np.zeros(5)
    expected[ROWS] = b * ((rhop.astype(np.float64) / rho0) ** gamma - 1.0)
    np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-9)
    assert out[4] == 0.0  # rho = rho0: no pressure


def test_marked_rows_count_those_outside_and_repeated():
    seen = np.zeros(4, dtype=np.uint8)
    outside, repeated = mark_rows(seen, np.array([0, 3, -1, 3, 7, 1], dtype=np.int64))
    assert (outside, repeated) == (2, 1)
    np.testing.assert_array_equal(seen, [1, 1, 0, 1])
    assert mark_rows(seen, np.array([2], dtype=np.int64)) == (0, 0)
    assert seen.all()
