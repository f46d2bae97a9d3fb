"""from_arrays (flowstruct.io.arrays): the same Dataset as open_history presents, built from
arrays, with its defaults and its refusals; and the one layout both share
(flowstruct.io.dataset)."""

import numpy as np
import pytest

from flowstruct import from_arrays
from solver.core import schema

X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
V = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])


def test_one_frame_gets_the_documented_layout_and_defaults():
    ds = from_arrays(X, V, 2.0, np.full(3, 1000.0), 0.1)
    assert dict(ds.sizes) == {"time": 1, "particle": 3, "space": 2}
    assert ds.position.dims == ("time", "particle", "space")
    assert ds.density.dims == ("time", "particle") and ds.mass.dims == ("particle",)
    np.testing.assert_array_equal(ds.time, [0.0])
    np.testing.assert_array_equal(ds.particle, [0, 1, 2])
    np.testing.assert_array_equal(ds.space, ["x", "y"])
    np.testing.assert_array_equal(ds.mass, [2.0, 2.0, 2.0])  # a scalar is every particle's
    np.testing.assert_array_equal(ds.kind, [schema.KIND_FLUID] * 3)
    assert np.isnan(ds.pressure).all()
    assert (ds.attrs["kernel"], ds.attrs["dimension"], ds.attrs["smoothing_length"]) == \
        ("wendland_c2", 2, 0.1)
    assert ds.kind.attrs["flag_meanings"] == " ".join(schema.KIND_NAMES)
    assert ds.velocity.attrs["units"] == "m s-1"


def test_many_frames_keep_their_times_ids_parents_and_attributes():
    frames = np.stack([X, X + 1.0])
    ds = from_arrays(frames, np.stack([V, V]), [1.0, 2.0, 3.0], np.full((2, 3), 1000.0), 0.1,
                     time=[0.5, 1.5], particle=[10, 20, 30], parent=[-1, 10, 10],
                     kind=[0, 0, 2], scene="test")
    np.testing.assert_array_equal(ds.time, [0.5, 1.5])
    np.testing.assert_array_equal(ds.parent, [-1, 10, 10])
    np.testing.assert_array_equal(ds.position[1], X + 1.0)
    assert ds.attrs["scene"] == "test"


@pytest.mark.parametrize("kwargs,message", [
    ({"kind": [0, 0, 9]}, "unknown code"),
    ({"particle": [1, 1, 2]}, "unique ids"),
    ({"parent": [-1, 0, 7]}, "not particle ids"),
    ({"time": [0.0, 1.0]}, r"time must have shape \(1,\)"),
    ({"dimension": 3}, "contradicts position"),
])
def test_inconsistent_arrays_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        from_arrays(X, V, 1.0, np.full(3, 1000.0), 0.1, **kwargs)


def test_shapes_must_match_position():
    with pytest.raises(ValueError, match="density must have shape"):
        from_arrays(X, V, 1.0, np.full(4, 1000.0), 0.1)
    with pytest.raises(ValueError, match="last axis"):
        from_arrays(np.zeros((3, 4)), np.zeros((3, 4)), 1.0, np.ones(3), 0.1)
