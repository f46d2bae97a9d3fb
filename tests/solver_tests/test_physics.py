"""The equation of state's powers (solver.core.physics.power) against NumPy's.

Tait's gamma = 7 and the sound speed's exponent 3 are taken by repeated squaring, a few
roundings instead of pow's one, whose errors the squarings double: within 8 ulps (8 x
2.2e-16 relative) of NumPy's float64 power up to x^16 (measured: 4 at x^16, 2 at x^7),
over the densities a weakly compressible run meets and far beyond. Other exponents
go to math.pow and agree to 1 ulp. A wrong multiplication in the squaring (x^6 for x^7)
is off by a factor x, 1% at a 1% compression.
"""

import math

import numpy as np
import pytest

from solver.core.physics import power, sound_speed, tait_pressure

RATIOS = np.concatenate([np.linspace(0.5, 1.5, 101), [1e-3, 1e3, 1.0 + 1e-9]])


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0, 3.0, 7.0, 16.0])
def test_whole_powers_by_squaring_match_numpy(exponent):
    got = np.array([power(float(x), exponent) for x in RATIOS])
    np.testing.assert_allclose(got, RATIOS ** exponent, rtol=8 * 2.2e-16, atol=0)


@pytest.mark.parametrize("exponent", [0.5, 1.0 / 7.0, 3.5, 17.0, -1.0])
def test_other_powers_are_math_pow(exponent):
    for x in RATIOS:
        assert power(float(x), exponent) == math.pow(float(x), exponent)


def test_tait_and_sound_speed_at_one_percent_compression():
    # p = B ((rho/rho0)^7 - 1), c = c_s (rho/rho0)^3 with rho0 = 1000, c_s = 20, B = c_s^2 rho0 / 7
    rho0, c_s, gamma = 1000.0, 20.0, 7.0
    b = c_s**2 * rho0 / gamma
    rho = 1010.0
    assert tait_pressure(rho, rho0, b, gamma, 0.0) == pytest.approx(
        b * (1.01**7 - 1.0), rel=1e-13)
    assert sound_speed(rho, rho0, c_s, gamma) == pytest.approx(c_s * 1.01**3, rel=1e-14)
