"""No silent truncation: a time or a time window outside a history is refused, with its
time range named (flowstruct.lagrangian.time_window), by every function that takes one."""

import math

import numpy as np
import pytest

import flowstruct
from flowstruct.lagrangian.time_window import frame_index

TIMES = (0.0, 0.1, 0.2, 0.3)


def _strain_history(s=0.4):
    """A 2D linear strain x = x0 exp(s t), y = y0 exp(-s t) on a jittered lattice."""
    rng = np.random.default_rng(3)
    g = np.arange(12) * 0.1
    gx, gy = np.meshgrid(g, g)
    x0 = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.02, 0.02, (144, 2))
    pos = np.stack([x0 * [math.exp(s * t), math.exp(-s * t)] for t in TIMES])
    vel = pos * [s, -s]
    return flowstruct.from_arrays(pos, vel, 1.0, np.ones(pos.shape[:2]), 0.15,
                                  time=np.asarray(TIMES))


@pytest.fixture(scope="module")
def history():
    return _strain_history()


def test_frame_index_inside_the_range_is_the_nearest_frame(history):
    assert frame_index(history, 0.0) == 0
    assert frame_index(history, 0.14) == 1
    assert frame_index(history, 0.3) == 3
    # within half a frame interval of the ends: the end frame
    assert frame_index(history, 0.349) == 3
    assert frame_index(history, -0.049) == 0


@pytest.mark.parametrize("t", [0.351, 5.0, -0.06, math.nan, math.inf])
def test_frame_index_outside_the_range_names_the_range(history, t):
    with pytest.raises(ValueError, match=r"outside the history's time range 0 to 0\.3 s "
                                         r"\(4 frames\)"):
        frame_index(history, t, what="t1")


def test_ftle_field_refuses_a_horizon_beyond_the_history(history):
    with pytest.raises(ValueError, match=r"ftle_field: t1 = 5\.0 s is outside .* 0 to 0\.3 s"):
        flowstruct.ftle_field(history, 0.0, 5.0)
    with pytest.raises(ValueError, match="ftle_field: t0"):
        flowstruct.ftle_field(history, -1.0, 0.3)
    field = flowstruct.ftle_field(history, 0.0, 0.3)  # the whole history is fine
    assert field.attrs["T"] == pytest.approx(0.3)


def test_lavd_refuses_a_window_beyond_the_history(history):
    with pytest.raises(ValueError, match=r"lavd: t1 = 2\.0 s is outside"):
        flowstruct.lavd(history, 0.0, 2.0)
    field = flowstruct.lavd(history, 0.0, 0.3)
    assert field.attrs["t1"] == pytest.approx(0.3)
    # a uniform strain has a uniform vorticity (zero): its deviation is zero everywhere
    assert np.nanmax(np.abs(field.values)) < 1e-9


def test_pairs_refuse_a_reference_time_beyond_the_history(history):
    with pytest.raises(ValueError, match=r"make_pairs: time = 1\.0 s is outside"):
        flowstruct.make_pairs(history, time=1.0)
    pairs = flowstruct.make_pairs(history, time=0.0)
    # the measures over the pairs run over the history's own frames, never past them
    d = flowstruct.relative_dispersion(history, pairs)
    assert d.sizes["time"] == len(TIMES)
