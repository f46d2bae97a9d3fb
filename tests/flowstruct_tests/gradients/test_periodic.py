"""flowstruct.gradients.periodic: the periodic box read from a history's attributes, the
minimum image and user-given periods, against hand-computed answers."""

import numpy as np
import pytest

from flowstruct.gradients.periodic import minimum_image, periodic_box, periods


def test_box_from_attributes_and_its_period():
    box = periodic_box({"periodic": [1, 0], "domain_lower": [0.0, -1.0],
                        "domain_upper": [2.0, 1.0]}, 2)
    assert box.periodic.tolist() == [True, False]
    np.testing.assert_array_equal(box.period, [2.0, 0.0])
    plain = periodic_box({}, 3)
    assert not plain.periodic.any() and plain.lower is None
    np.testing.assert_array_equal(plain.period, np.zeros(3))


@pytest.mark.parametrize("attrs,name", [({"periodic": [1, 0, 0]}, "periodic"),
                                        ({"periodic": [1, 0]}, "domain_lower")])
def test_bad_attributes_are_named(attrs, name):
    with pytest.raises(ValueError, match=name):
        periodic_box(attrs, 2)


def test_minimum_image_by_hand():
    delta = np.array([[0.7, 0.7], [-0.6, 0.2], [0.4, -3.0]])
    out = minimum_image(delta, [1.0, 0.0])
    # x wraps on a period of 1 (0.7 -> -0.3, -0.6 -> 0.4, 0.4 stays); y does not wrap.
    np.testing.assert_allclose(out, [[-0.3, 0.7], [0.4, 0.2], [0.4, -3.0]], rtol=0,
                               atol=1e-15)
    assert minimum_image(delta, [0.0, 0.0]) is delta  # nothing periodic: no copy


def test_periods_normalised():
    np.testing.assert_array_equal(periods(None, 3), np.zeros(3))
    np.testing.assert_array_equal(periods([1.5, np.nan, -2.0], 3), [1.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="3 entries"):
        periods([1.0, 2.0], 3)
