"""The closed-form flows of flowstruct.lagrangian.analytic_flows and their RK4 advection,
against exact flow maps: ``x(T) = expm(G T) x0`` for a steady linear flow (3D), the same
through the three velocity forms advect takes, and the double gyre's fixed points."""

import math

import numba
import numpy as np
import pytest
from scipy.linalg import expm

from flowstruct import advect, double_gyre, linear_flow

#: A 3D gradient with strain, rotation and shear: no special structure to hide errors.
G = np.array([[0.3, -0.8, 0.1], [0.8, -0.1, 0.2], [0.0, 0.4, -0.2]])
X0 = np.random.default_rng(3).uniform(-1.0, 1.0, (50, 3))


def test_linear_flow_map_is_the_matrix_exponential():
    T = 2.0
    exact = X0 @ expm(G * T).T
    x1 = advect(linear_flow(G), X0, 0.0, T, dt=0.01)
    # RK4's global error O(dt^4) on |G| ~ 1 over T = 2: about 1e-9 here.
    np.testing.assert_allclose(x1, exact, rtol=0, atol=1e-8)
    # Backwards returns to the seeds.
    np.testing.assert_allclose(advect(linear_flow(G), x1, T, -T, dt=0.01), X0, atol=1e-8)


def test_the_three_velocity_forms_agree():
    @numba.njit
    def point(x, t, out):
        for i in range(3):
            out[i] = G[i, 0] * x[0] + G[i, 1] * x[1] + G[i, 2] * x[2]

    compiled = advect(linear_flow(G), X0, 0.0, 1.0, steps=40)
    by_point = advect(point, X0, 0.0, 1.0, steps=40)
    vectorised = advect(lambda x, t: x @ G.T, X0, 0.0, 1.0, steps=40)
    np.testing.assert_allclose(by_point, compiled, rtol=0, atol=1e-13)
    np.testing.assert_allclose(vectorised, compiled, rtol=0, atol=1e-13)


def test_double_gyre_centres_stay_without_the_oscillation():
    # epsilon = 0: a steady pair of gyres; (0.5, 0.5) and (1.5, 0.5) are elliptic fixed
    # points, (1, 0) and (1, 1) hyperbolic ones: none moves.
    fixed = np.array([[0.5, 0.5], [1.5, 0.5], [1.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(advect(double_gyre(epsilon=0.0), fixed, 0.0, 10.0), fixed,
                               atol=1e-12)
    # The velocity itself, calling the flow: u = -pi A sin(pi x) cos(pi y), v = 0 at y = 0.
    v = double_gyre(epsilon=0.0)(np.array([[0.25, 0.0]]), 0.0)
    np.testing.assert_allclose(v[0], [-math.pi * 0.1 * math.sin(math.pi * 0.25), 0.0],
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("bad", [np.zeros((2, 3)), np.zeros((4, 4))])
def test_linear_flow_refuses_a_gradient_that_is_not_2x2_or_3x3(bad):
    with pytest.raises(ValueError, match="2x2 or 3x3"):
        linear_flow(bad)
