"""The per-particle bodies of the pair loops (solver.backends.passes), against sums worked
by hand on a few particles, and against exact answers for linear fields on a disordered
periodic lattice (the corrected operators).

The bodies run through the CPU's one-line prange shells (solver.backends.cpu, and the
gathers of solver.backends.cpu_gather), which the stepper compiles with the same record
types: the cached shells, not a second compilation of every body.

Hand cases use a kernel of ``h = 0.1``, ``w_factor = 2`` and ``dw_factor = 3`` (distinct,
so that a factor taken for another shows) and Wendland C2, ``f(q) = (1 - q/2)^4 (2q + 1)``:
``f(0) = 1``, ``f(1) = 3/16``, ``f(1.5) = 1/64``, ``f'(1) = -5/8``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_pair_terms import developed_state, records

from solver.backends import cpu, cpu_gather
from solver.backends.passes import (
    Correction,
    CorrectedTerms,
    FluidTerms,
    KernelTerms,
    NeighbourList,
    PairTerms,
    Particles,
    Rates,
    ShiftingGradients,
    lower_fluid_partner,
    store_pressure,
)
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_TRACER

KERNEL = KernelTerms(0, 0.1, 2.0, 3.0)
F1, F15, DF1 = 3.0 / 16.0, 1.0 / 64.0, -5.0 / 8.0
#: grad = dW/dr / r at q = 1: dw_factor f'(1) / r
GRAD1 = 3.0 * DF1 / 0.1


def fluid_terms(rho0=2.8, background=5.0, clamp=False, gravity=(0.0, 0.0, 0.0), c_s=10.0):
    return FluidTerms(rho0, 100.0, 7.0, background, clamp, c_s, 0.5, np.array(gravity))


def hand(x, kind, lists, mass=None, density=None, pressure=None, velocity=None):
    """Particles at ``x`` (2D) with neighbour ``lists`` (one list per row)."""
    x = np.array(x, dtype=float)
    n = len(x)
    nbr = np.zeros((n, n + 1), dtype=np.int32)
    for a, listed in enumerate(lists):
        nbr[a, :len(listed)] = listed
    count = np.array([len(listed) for listed in lists], dtype=np.int32)
    ones = np.ones(n)
    pressure = np.zeros(n) if pressure is None else np.array(pressure, dtype=float)
    density = ones.copy() if density is None else np.array(density, dtype=float)
    particles = Particles(x, np.zeros((n, 2)) if velocity is None else np.array(velocity,
                                                                                 float),
                          ones.copy() if mass is None else np.array(mass, dtype=float),
                          density, pressure, np.full(n, 10.0),
                          np.array(kind, dtype=np.int8), pressure / density**2)
    box = NeighbourList(nbr, count, np.zeros(3, dtype=np.bool_), np.ones(3))
    return particles, box


F, W, T = KIND_FLUID, KIND_BOUNDARY, KIND_TRACER

#: fluid a at the origin, fluid b at q = 1, wall c at q = 1.5, fluid d beyond the support.
FOUR = dict(x=[[0.0, 0.0], [0.1, 0.0], [0.0, 0.15], [0.5, 0.0]], kind=[F, F, W, F],
            lists=[[1, 2, 3], [0, 2], [0, 1], [0]], mass=[1.0, 2.0, 3.0, 4.0])


def tait(rho, fluid):
    return fluid.tait_b * ((rho / fluid.rho0) ** fluid.gamma - 1.0) + fluid.background


def test_summation_density_by_hand():
    particles, box = hand(**FOUR)
    fluid = fluid_terms()
    cpu_gather.density_pass(particles, fluid, KERNEL, box, np.array([0]))
    rho = 2.0 * (1.0 * 1.0 + 2.0 * F1 + 3.0 * F15)  # self, b, the wall; d beyond 2h: 0
    assert particles.density[0] == pytest.approx(rho, rel=1e-15)
    p = tait(rho, fluid)
    assert particles.pressure[0] == pytest.approx(p, rel=1e-13)
    assert particles.pressure_term[0] == pytest.approx(p / rho**2, rel=1e-13)
    assert particles.sound[0] == pytest.approx(10.0 * (rho / 2.8) ** 3, rel=1e-14)
    np.testing.assert_array_equal(particles.density[1:], 1.0)  # only the rows given


def test_negative_pressure_is_clamped_where_asked():
    particles, box = hand(**FOUR)
    fluid = fluid_terms(rho0=3.0, background=0.0, clamp=True)
    cpu_gather.density_pass(particles, fluid, KERNEL, box, np.array([0]))
    assert particles.density[0] < 3.0
    assert particles.pressure[0] == 0.0 and particles.pressure_term[0] == 0.0
    fluid = fluid._replace(clamp_negative=False)
    cpu_gather.density_pass(particles, fluid, KERNEL, box, np.array([0]))
    assert particles.pressure[0] == pytest.approx(tait(particles.density[0], fluid), rel=1e-13)
    assert particles.pressure[0] < 0.0


def test_half_density_equals_the_gather():
    """Each fluid pair once (density_half_at, through cpu.density_pass) and the gather
    (density_at): the same density, to round-off."""
    gathered, box = hand(**FOUR)
    fluid, rows = fluid_terms(), np.array([0, 1, 3])
    cpu_gather.density_pass(gathered, fluid, KERNEL, box, rows)
    halved, box = hand(**FOUR)
    blocks = cpu.pair_blocks(rows, 4, 2, np.float64)
    cpu.density_pass(halved, fluid, KERNEL, box, blocks, rows)
    np.testing.assert_allclose(halved.density, gathered.density, rtol=1e-15)
    assert halved.density[3] == pytest.approx(2.0 * 4.0, rel=1e-15)  # alone: its self term


def test_a_wall_below_the_tait_curve_has_an_infinite_pressure_term():
    particles, _ = hand(**FOUR)
    store_pressure(particles, 2, -1e9, 0.0)
    assert particles.pressure[2] == -1e9 and particles.pressure_term[2] == -np.inf


def test_equation_of_state_of_the_carried_density():
    particles, _ = hand(**dict(FOUR, density=[2.9, 2.7, 5.0, 2.8]))
    fluid = fluid_terms()
    cpu.equation_of_state_pass(particles, fluid)
    for a, rho in ((0, 2.9), (1, 2.7), (3, 2.8)):
        assert particles.density[a] == rho
        assert particles.pressure[a] == pytest.approx(tait(rho, fluid), rel=1e-13)
    assert particles.pressure[3] == 5.0  # rho0: the background
    assert particles.pressure[2] == 0.0 and particles.sound[2] == 10.0  # the wall's own


def test_wall_pressure_extrapolated_from_the_fluid():
    """Adami et al. (2012): ``p_w = (sum_f p_f W + g . sum_f rho_f (x_w - x_f) W) / sum_f W``;
    a wall with no fluid near takes the background state."""
    g = (0.0, -9.81, 0.0)
    particles, box = hand(x=[[0.0, 0.0], [0.1, 0.0], [0.0, 0.15], [3.0, 3.0]],
                          kind=[W, F, F, W], lists=[[1, 2], [0, 2], [0, 1], []],
                          density=[1.0, 2.8, 2.9, 1.0], pressure=[0.0, 10.0, 20.0, 0.0])
    fluid = fluid_terms(gravity=g)
    cpu.wall_pass(particles, fluid, KERNEL, box, np.array([0, 3]))
    hydro = 2.9 * (9.81 * 0.15) * F15  # g . (x_w - x_f) = -9.81 * -0.15 for the upper one
    p = (10.0 * F1 + 20.0 * F15 + hydro) / (F1 + F15)
    rho = 2.8 * (1.0 + (p - 5.0) / 100.0) ** (1.0 / 7.0)
    assert particles.pressure[0] == pytest.approx(p, rel=1e-14)
    assert particles.density[0] == pytest.approx(rho, rel=1e-14)
    assert particles.mass[0] == pytest.approx(rho * 0.5, rel=1e-14)
    assert particles.sound[0] == pytest.approx(10.0 * (rho / 2.8) ** 3, rel=1e-13)
    assert particles.pressure[3] == 5.0 and particles.density[3] == pytest.approx(2.8)
    assert particles.pressure[1] == 10.0  # fluid rows untouched


def test_tracer_velocity_is_the_shepard_interpolation():
    particles, box = hand(x=[[0.0, 0.0], [0.1, 0.0], [0.0, 0.15], [3.0, 3.0]],
                          kind=[T, F, F, T], lists=[[1, 2], [], [], []],
                          mass=[1.0, 1.0, 3.0, 1.0], density=[1.0, 2.0, 1.5, 1.0],
                          velocity=[[9.0, 9.0], [1.0, 2.0], [3.0, -1.0], [9.0, 9.0]])
    transport = np.full((4, 2), np.nan)
    cpu.tracer_velocity_pass(particles, KERNEL, box, transport)
    w1, w2 = 0.5 * F1, 2.0 * F15  # m / rho f(q): the kernel's factor cancels
    u = (w1 * np.array([1.0, 2.0]) + w2 * np.array([3.0, -1.0])) / (w1 + w2)
    np.testing.assert_allclose(transport[0], u, rtol=1e-15)
    np.testing.assert_array_equal(particles.velocity[0], transport[0])
    np.testing.assert_array_equal(transport[3], [0.0, 0.0])  # no fluid near: it stops
    assert np.isnan(transport[1]).all()  # fluid rows are not the tracer pass's


def test_concentration_gradient_points_to_the_denser_side():
    particles, box = hand(x=[[0.0, 0.0], [0.1, 0.0], [0.3, 0.0], [0.4, 0.0], [0.5, 0.0]],
                          kind=[F] * 5, lists=[[1], [0], [3, 4], [2, 4], [2, 3]],
                          mass=[1.0, 2.0, 1.0, 1.0, 1.0], density=[1.0, 4.0, 1.0, 1.0, 1.0])
    grad_c = np.zeros((5, 2))
    cpu.concentration_gradient(particles, KERNEL, box, grad_c)
    # V_b dw_factor f'(1) / r x_ab = 0.5 * 3 * (-5/8) / 0.1 * (-0.1, 0)
    np.testing.assert_allclose(grad_c[0], [0.9375, 0.0], rtol=1e-15)
    assert grad_c[3] == pytest.approx([0.0, 0.0], abs=1e-14)  # between two alike, to round-off


def test_pressure_force_and_xsph_of_a_pair_by_hand():
    particles, box = hand(x=[[0.0, 0.0], [0.1, 0.0]], kind=[F, F], lists=[[1], [0]],
                          mass=[1.0, 2.0], density=[2.0, 3.0], pressure=[4.0, 9.0],
                          velocity=[[1.0, 0.5], [0.0, 0.0]])
    acc, xsph = np.zeros((2, 2)), np.zeros((2, 2))
    cpu_gather.force_pass(particles, KERNEL, PairTerms(0.0, 0.0, 0.0, 0.25), box, acc, xsph,
                          np.array([0, 1]))
    pt = 4.0 / 4.0 + 9.0 / 9.0  # p_a / rho_a^2 + p_b / rho_b^2
    # -m_b pt grad_a W_ab, grad_a W_ab = GRAD1 x_ab, x_ab = (-0.1, 0)
    np.testing.assert_allclose(acc[0], [-2.0 * pt * GRAD1 * -0.1, 0.0], rtol=1e-15)
    np.testing.assert_allclose(1.0 * acc[0] + 2.0 * acc[1], 0.0, atol=1e-15)  # Newton
    # eps m_b W_ab / rho_ab (v_b - v_a), rho_ab = 2.5, W_ab = w_factor f(1)
    np.testing.assert_allclose(xsph[0], 0.25 * 2.0 * 2.0 * F1 / 2.5 * np.array([-1.0, -0.5]),
                               rtol=1e-15)
    np.testing.assert_allclose(xsph[1], 0.25 * 1.0 * 2.0 * F1 / 2.5 * np.array([1.0, 0.5]),
                               rtol=1e-15)


def test_continuity_and_diffusion_by_hand():
    """``drho_a = m_b v_ab . grad_a W_ab + 2 D (rho_a - rho_b + rho_ba^H) grad m_b / rho_b``;
    with gravity the hydrostatic difference cancels the diffusion of a column at rest."""
    diffusion = 0.05
    rows = np.array([0, 1])

    def rate(velocity, gravity):
        particles, box = hand(x=[[0.0, 0.0], [0.0, 0.1]], kind=[F, F], lists=[[1], [0]],
                              mass=[1.0, 2.0], density=[1000.0, 990.0], velocity=velocity)
        drho = np.zeros(2)
        cpu_gather.continuity_pass(particles, fluid_terms(1000.0, 0.0, gravity=gravity),
                                   KERNEL, diffusion, box, drho, rows)
        return drho

    # b 0.1 above a, g = -10: rho_ba^H = -rho0 g . x_ab / c_s^2 = -10 = rho_b - rho_a
    still = rate([[0.0, 0.0], [0.0, 0.0]], (0.0, -10.0, 0.0))
    np.testing.assert_array_equal(still, [0.0, 0.0])
    moving = rate([[0.0, 1.0], [0.0, 0.0]], (0.0, 0.0, 0.0))
    continuity = 2.0 * (1.0 * -0.1) * GRAD1  # m_b (v_ab . x_ab) grad
    diffuse = 2.0 * diffusion * 10.0 * GRAD1 * 2.0 / 990.0
    assert moving[0] == pytest.approx(continuity + diffuse, rel=1e-14)


def test_lower_fluid_partner():
    kind = np.array([F, F, W], dtype=np.int8)
    assert lower_fluid_partner(kind, 1, 0) == (True, True)  # done from row 0
    assert lower_fluid_partner(kind, 0, 1) == (True, False)
    assert lower_fluid_partner(kind, 1, 2) == (False, False)  # walls: from the fluid's row


# ---- the corrected operators: exact for linear fields on any arrangement ---------------

SLOPE_RHO = np.array([3.0, -7.0])
GRAD_V = np.array([[0.5, -1.0], [2.0, 0.25]])
SLOPE_P = np.array([50.0, -20.0])


@pytest.fixture(scope="module")
def lattice():
    """The disordered periodic lattice (64 fluid particles) with linear fields, its
    correction, its gradients and the corrected rates; and the rows whose support does
    not cross the periodic seams (where the stored linear fields are continuous)."""
    s = developed_state("taylor_green_2d", seed=1)
    x = s["position"]
    s["density"] = 1000.0 + x @ SLOPE_RHO
    s["velocity"] = x @ GRAD_V.T
    s["pressure"] = 100.0 + x @ SLOPE_P
    s["pressure_term"] = s["pressure"] / s["density"] ** 2
    r = records(s)
    n = x.shape[0]
    correction = Correction(np.full((n, 3, 3), np.nan), np.full(n, np.nan))
    cpu.correction_pass(r["particles"], r["kernel"], r["neighbours"], correction)
    gradients = ShiftingGradients(np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3)))
    cpu.shifting_gradients_pass(r["particles"], r["kernel"], r["neighbours"], correction,
                                gradients)
    rates = Rates(np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)))
    terms = CorrectedTerms(0.0, 0.0, 0.0, 1e-4 * r["kernel"].h ** 2, 0.0, 0.0)
    cpu.corrected_force_pass(r["particles"], r["fluid"], r["kernel"], terms, r["neighbours"],
                             correction, rates)
    inner = np.flatnonzero(np.all((x > 0.35) & (x < 0.65), axis=1))
    return s, r, correction, gradients, rates, inner


def test_correction_is_the_inverse_moment_matrix(lattice):
    s, r, correction, *_, inner = lattice
    k = r["kernel"]
    assert inner.size >= 4
    for a in inner:
        b = s["nbr"][a, :s["count"][a]]
        d = s["position"][a] - s["position"][b]
        d -= np.round(d)  # the unit box's minimum image
        q = np.hypot(*d.T) / k.h
        inside = (q < 2.0) & (q > 0.0)
        dwdr_r = k.dw_factor * -5.0 * q * np.maximum(1 - q / 2, 0) ** 3 / (q * k.h)
        volume = s["mass"][b] / s["density"][b]
        m = -np.einsum("b,bi,bj->ij", (volume * dwdr_r)[inside], d[inside], d[inside])
        np.testing.assert_allclose(correction.matrix[a, :2, :2], np.linalg.inv(m),
                                   rtol=1e-12, atol=1e-12 * np.abs(np.linalg.inv(m)).max())
        np.testing.assert_array_equal(correction.matrix[a, 2], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(correction.complete, 1.0)  # full lattice, no walls


def test_corrected_gradients_are_exact_for_linear_fields(lattice):
    *_, gradients, _, inner = lattice
    for a in inner:
        np.testing.assert_allclose(gradients.grad_rho[a], [*SLOPE_RHO, 0.0], rtol=1e-10)
        np.testing.assert_allclose(gradients.grad_v[a, :2, :2], GRAD_V, rtol=1e-10)
        assert not np.any(gradients.grad_v[a, 2])


def test_corrected_rates_are_exact_for_linear_fields(lattice):
    """``dv/dt = -grad p / rho`` and ``drho/dt = -rho div v`` (no diffusion, no viscosity)."""
    s, *_, rates, inner = lattice
    for a in inner:
        rho = s["density"][a]
        np.testing.assert_allclose(rates.acceleration[a], -SLOPE_P / rho, rtol=1e-10)
        assert rates.drho[a] == pytest.approx(-rho * np.trace(GRAD_V), rel=1e-10)
    assert not np.any(rates.xsph)
