"""The per-particle bodies of the predictor-corrector (solver.backends.integration_bodies),
called one particle at a time on hand-computed states: one particle of each kind (fluid,
tracer, inlet, boundary) in 2D, and 3D where a body has a 3D branch.

Every update is a few multiply-adds, so the answers are exact (compared bit for bit)
except where a square root or a modulo rounds (stated per test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.backends import integration_bodies as ib
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

#: Rows 0..3: fluid, tracer, inlet, boundary.
KINDS = np.array([KIND_FLUID, KIND_TRACER, KIND_INLET, KIND_BOUNDARY], dtype=np.int8)
FLUID, TRACER, INLET, WALL = range(4)


def state(dim=2):
    """``(x0, v0, acceleration, xsph)`` of the four rows, each entry distinct."""
    x0 = np.arange(4 * dim, dtype=float).reshape(4, dim) * 0.125
    v0 = 1.0 + np.arange(4 * dim, dtype=float).reshape(4, dim)
    acceleration = -2.0 * (1.0 + np.arange(4 * dim, dtype=float).reshape(4, dim))
    xsph = 0.5 - 0.25 * np.arange(4 * dim, dtype=float).reshape(4, dim)
    return x0, v0, acceleration, xsph


def run(body, *args, rows=range(4)):
    return [body(a, *args) for a in rows]


@pytest.mark.parametrize("dim", [2, 3])
def test_advance_moves_each_kind_by_its_rule(dim):
    x0, v0, acc, xsph = state(dim)
    dt = 0.5
    x, v = np.full_like(x0, np.nan), np.full_like(v0, np.nan)
    run(ib.advance_at, x0, v0, acc, xsph, KINDS, dt, (x, v))
    # fluid: v = v0 + dt a, x = x0 + dt (v + xsph)
    np.testing.assert_array_equal(v[FLUID], v0[FLUID] + dt * acc[FLUID])
    np.testing.assert_array_equal(x[FLUID], x0[FLUID] + dt * (v[FLUID] + xsph[FLUID]))
    # tracer: moved with the interpolated velocity the tracer pass left in xsph
    np.testing.assert_array_equal(v[TRACER], xsph[TRACER])
    np.testing.assert_array_equal(x[TRACER], x0[TRACER] + dt * xsph[TRACER])
    # inlet: its prescribed velocity
    np.testing.assert_array_equal(v[INLET], v0[INLET])
    np.testing.assert_array_equal(x[INLET], x0[INLET] + dt * v0[INLET])
    # boundary: fixed
    np.testing.assert_array_equal(x[WALL], x0[WALL])
    np.testing.assert_array_equal(v[WALL], v0[WALL])


def test_advance_of_a_fluid_particle_by_hand():
    x0, v0 = np.array([[1.0, 2.0]]), np.array([[0.5, -1.0]])
    acc, xsph = np.array([[4.0, 2.0]]), np.array([[0.25, 0.0]])
    x, v = np.zeros((1, 2)), np.zeros((1, 2))
    ib.advance_at(0, x0, v0, acc, xsph, KINDS[:1], 0.25, (x, v))
    np.testing.assert_array_equal(v, [[1.5, -0.5]])  # 0.5 + 0.25 * 4, -1 + 0.25 * 2
    np.testing.assert_array_equal(x, [[1.4375, 1.875]])  # 1 + 0.25 (1.5 + 0.25), 2 - 0.125


@pytest.mark.parametrize("dim", [2, 3])
def test_extrapolate_doubles_the_half_step(dim):
    x0, v0, x_half, v_half = state(dim)
    x, v = np.full_like(x0, np.nan), np.full_like(v0, np.nan)
    run(ib.extrapolate_at, x0, v0, x_half, v_half, KINDS, x, v)
    for row in (FLUID, TRACER, INLET):  # every moving particle: x = 2 x_half - x0
        np.testing.assert_array_equal(x[row], 2.0 * x_half[row] - x0[row])
    np.testing.assert_array_equal(v[FLUID], 2.0 * v_half[FLUID] - v0[FLUID])
    for row in (TRACER, INLET):  # their velocity is not integrated
        np.testing.assert_array_equal(v[row], v_half[row])
    np.testing.assert_array_equal(x[WALL], x0[WALL])
    np.testing.assert_array_equal(v[WALL], v0[WALL])


def test_advance_density_only_for_fluid():
    rho0, drho = np.array([1000.0, 1001.0, 1002.0, 1003.0]), np.array([8.0, 9.0, 10.0, 11.0])
    out = np.zeros(4)
    run(ib.advance_density_at, rho0, drho, KINDS, 0.125, out)
    np.testing.assert_array_equal(out, [1001.0, 1001.0, 1002.0, 1003.0])


def test_gravity_is_added_to_fluid_only():
    acc = np.ones((4, 3))
    run(ib.add_gravity_at, acc, KINDS, np.array([0.5, 0.0, -9.75]))
    np.testing.assert_array_equal(acc[FLUID], [1.5, 1.0, -8.75])
    np.testing.assert_array_equal(acc[1:], np.ones((3, 3)))


def test_fickian_shift_moves_fluid_against_the_gradient():
    x = np.ones((4, 2))
    grad_c = np.tile([2.0, -4.0], (4, 1))
    run(ib.shift_at, x, grad_c, KINDS, 0.125)
    np.testing.assert_array_equal(x[FLUID], [0.75, 1.5])
    np.testing.assert_array_equal(x[1:], np.ones((3, 2)))


def corrected_shift(dim, d, cap, grad_c):
    """The corrected shift of the four rows, with ``grad v`` and ``grad rho`` set so each
    field's change is a plain number."""
    n = 4
    x, v, rho = np.zeros((n, dim)), np.ones((n, dim)), np.full(n, 1000.0)
    grad_v = np.zeros((n, 3, 3))
    grad_v[:, 0, 0], grad_v[:, 1, 1] = 2.0, -1.0  # dv_x/dx = 2, dv_y/dy = -1
    if dim == 3:
        grad_v[:, 2, 2] = 4.0
    grad_rho = np.tile([10.0, 20.0, 30.0], (n, 1))
    gradients = (np.tile(grad_c, (n, 1)), grad_v, grad_rho)
    run(ib.shift_corrected_at, (x, v, rho), gradients, KINDS, d, cap)
    return x, v, rho


def test_corrected_shift_moves_the_fields_along():
    """``dr = -d grad C`` under the cap; ``v += grad v . dr``, ``rho += grad rho . dr``."""
    x, v, rho = corrected_shift(2, 0.5, 1.0, [0.25, -0.5, 7.0])  # grad C_z unread in 2D
    np.testing.assert_array_equal(x[FLUID], [-0.125, 0.25])
    np.testing.assert_array_equal(v[FLUID], [1.0 + 2.0 * -0.125, 1.0 - 0.25])
    assert rho[FLUID] == 1000.0 + 10.0 * -0.125 + 20.0 * 0.25
    np.testing.assert_array_equal(x[1:], 0.0)
    np.testing.assert_array_equal(v[1:], 1.0)
    np.testing.assert_array_equal(rho[1:], 1000.0)


def test_corrected_shift_is_capped_along_its_direction():
    """A shift (3, 4, 12) long 13 is cut to ``cap = 1.3``: (0.3, 0.4, 1.2) (to round-off)."""
    x, v, rho = corrected_shift(3, 1.0, 1.3, [-3.0, -4.0, -12.0])
    np.testing.assert_allclose(x[FLUID], [0.3, 0.4, 1.2], rtol=1e-15)
    assert math.isclose(np.linalg.norm(x[FLUID]), 1.3, rel_tol=1e-15)
    np.testing.assert_allclose(v[FLUID], [1.6, 0.6, 5.8], rtol=1e-15)
    assert math.isclose(rho[FLUID], 1000.0 + 3.0 + 8.0 + 36.0, rel_tol=1e-15)


def test_speeds_of_fluid_and_of_the_other_kinds():
    v = np.array([[3.0, 4.0], [30.0, 40.0], [1.0, 1.0], [2.0, 2.0]])
    a = np.array([[1.0, -2.0], [10.0, 20.0], [1.0, 1.0], [3.0, 3.0]])
    assert ib.speeds_at(FLUID, v, a, KINDS) == (25.0, 5.0, True)
    for row in (TRACER, INLET, WALL):  # they take no part in the time step
        assert ib.speeds_at(row, v, a, KINDS) == (0.0, 0.0, True)
    a[FLUID, 1] = np.nan
    assert ib.speeds_at(FLUID, v, a, KINDS)[2] is False
    v[FLUID, 0], a[FLUID, 1] = np.inf, 0.0
    assert ib.speeds_at(FLUID, v, a, KINDS)[2] is False


LOWER, UPPER = np.array([0.0, -1.0]), np.array([1.0, 1.0])
PERIODIC = np.array([True, False])


@pytest.mark.parametrize(("x", "wrapped"), [
    (0.25, 0.25), (1.25, 0.25), (-0.25, 0.75), (3.5, 0.5), (1.0, 0.0), (0.0, 0.0)])
def test_wrap_on_a_periodic_axis(x, wrapped):
    position = np.array([[x, 0.5]])
    assert ib.wrap_at(0, position, KINDS[:1], LOWER, UPPER, PERIODIC) is False
    assert position[0, 0] == pytest.approx(wrapped, abs=1e-15)
    assert 0.0 <= position[0, 0] < 1.0 and position[0, 1] == 0.5


def test_wrap_at_the_upper_edge_after_round_off_is_the_lower_edge():
    """``-1e-17`` wraps to ``1 - 1e-17``, which rounds to 1: the modulo's round-off."""
    position = np.array([[-1e-17, 0.0]])
    assert not ib.wrap_at(0, position, KINDS[:1], LOWER, UPPER, PERIODIC)
    assert position[0, 0] == 0.0


@pytest.mark.parametrize(("row", "x", "escaped"), [
    (FLUID, [0.5, 1.5], True), (TRACER, [0.5, -1.01], True), (INLET, [0.5, 1.0], False),
    (FLUID, [np.nan, 0.0], True), (FLUID, [0.5, np.inf], True), (WALL, [0.5, 9.0], False)])
def test_escape_on_a_closed_axis_or_a_non_finite_coordinate(row, x, escaped):
    position = np.zeros((4, 2))
    position[row] = x
    assert ib.wrap_at(row, position, KINDS, LOWER, UPPER, PERIODIC) is escaped


def test_displacement_is_periodic_aware():
    x0 = np.array([[0.95, 0.0], [0.5, 0.5], [0.0, 0.0], [0.0, 0.0]])
    x1 = np.array([[0.05, 0.3], [0.5, 0.9], [np.nan, 0.0], [5.0, 5.0]])
    periodic, length = np.array([True, False]), np.array([1.0, 2.0])
    d2 = run(ib.displacement2_at, x0, x1, KINDS, periodic, length)
    assert d2[FLUID] == pytest.approx(0.1**2 + 0.3**2, rel=1e-13)  # across the seam
    assert d2[TRACER] == pytest.approx(0.16, rel=1e-14)
    assert d2[INLET] == math.inf  # non-finite: the list is rebuilt, the step then fails
    assert d2[WALL] == 0.0  # walls do not move
