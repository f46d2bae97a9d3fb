"""LAVD (Haller et al. 2016) and its eddies: known answers on analytic flows."""

import numpy as np
import pytest
from _structure_flows import double_gyre_history, vortex_frames

import flowstruct


def test_lavd_of_a_uniform_vorticity_is_zero():
    """Solid rotation: omega = <omega> everywhere, so LAVD = 0 (to round-off; the corrected
    VGT is exact for linear fields)."""
    x = np.random.default_rng(0).uniform(-1, 1, (900, 2))
    v = np.stack([-x[:, 1], x[:, 0]], axis=1)
    ds = flowstruct.from_arrays(np.stack([x, x]), np.stack([v, v]), 1000 * 4 / 900,
                                np.full((2, 900), 1000.0), 0.12, time=[0.0, 2.0])
    field = flowstruct.lavd(ds, 0.0, 2.0)
    assert float(np.nanmax(np.abs(field))) < 1e-9
    assert field.attrs["units"] == "1"


def test_lavd_trapezoid_on_a_steady_vortex():
    """A steady Lamb-Oseen vortex on fixed particles: LAVD = |omega - <omega>| (t1 - t0)
    exactly, the trapezoid being exact for a constant integrand."""
    ds = vortex_frames([[(0.0, 0.0)]] * 3, n=40)
    field = flowstruct.lavd(ds, 0.0, 2.0)
    A = flowstruct.velocity_gradient(ds.isel(time=0))
    omega = flowstruct.vorticity(A).values
    volume = (ds.mass / ds.density.isel(time=0)).values
    expected = 2.0 * np.abs(omega - (omega * volume).sum() / volume.sum())
    np.testing.assert_allclose(field.values, expected, rtol=1e-12)


@pytest.fixture(scope="module")
def gyre():
    ds = double_gyre_history(n=(61, 31), frames=11)
    return ds, flowstruct.lavd(ds, 0.0, 10.0)


def test_double_gyre_two_eddies(gyre):
    """Over one period (T = 10) the double gyre's two gyres are the two rotationally
    coherent vortices: one eddy in each half of the domain, about mid-height, turning
    opposite ways (the gyres' vorticity signs)."""
    ds, field = gyre
    eddies = flowstruct.lavd_eddies(ds, field)
    assert eddies.sizes["eddy"] == 2
    centres = eddies.centre.values
    assert sorted(centres[:, 0] > 1.0) == [False, True]
    assert (np.abs(centres[:, 1] - 0.5) < 0.3).all()
    assert (eddies.convexity_deficiency.values <= 0.01).all()
    inside = eddies.eddy.values
    omega = flowstruct.vorticity(flowstruct.velocity_gradient(ds.isel(time=0))).values
    signs = {int(k): np.sign(np.median(omega[inside == k])) for k in range(2)}
    left = int(np.argmin(centres[:, 0]))
    assert signs[left] == -signs[1 - left]
