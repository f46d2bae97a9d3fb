"""The CPU backend's shells (solver.backends.cpu): which rows they visit, how they reduce,
and the scratch of the symmetric passes, on tiny hand states.

- the integration shells update exactly the ``rows`` they are given (the others keep a
  sentinel), with the bodies' formulas;
- the reductions (|v|max and |a|max with the finiteness flag, the first escaped row, the
  largest displacement) are those of the given rows;
- :func:`pair_blocks` gives one scratch row per fluid row and reuses a previous build's
  arrays when they fit;
- :func:`force_pass` sums its blocks' layers into the rates, ``eps`` applied to XSPH, to
  the same result (1e-13 of the largest value) whatever the number of layers, and equal to
  the gather (cpu_gather.force_pass, continuity_pass) on a disordered periodic state.

The symmetric passes on developed scenes (walls, 3D, both lists, thread counts) are in
test_force_pass.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_pair_terms import developed_state, records

from solver.backends import cpu, cpu_gather
from solver.backends.passes import ContinuityTerms, PairTerms
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

KINDS = np.array([KIND_FLUID, KIND_TRACER, KIND_FLUID, KIND_BOUNDARY, KIND_INLET],
                 dtype=np.int8)


def test_advance_updates_only_the_given_rows():
    x0 = np.arange(10, dtype=float).reshape(5, 2)
    v0, acc, xsph = np.ones((5, 2)), np.full((5, 2), 2.0), np.full((5, 2), 0.5)
    x, v = np.full((5, 2), np.nan), np.full((5, 2), np.nan)
    cpu.advance(x0, v0, acc, xsph, KINDS, 0.25, (x, v), np.array([0, 1, 4]))
    np.testing.assert_array_equal(v[0], [1.5, 1.5])  # fluid: v0 + dt a
    np.testing.assert_array_equal(x[0], x0[0] + 0.25 * (1.5 + 0.5))
    np.testing.assert_array_equal(x[1], x0[1] + 0.25 * 0.5)  # tracer: with xsph
    np.testing.assert_array_equal(x[4], x0[4] + 0.25)  # inlet: with v0
    assert np.isnan(x[[2, 3]]).all() and np.isnan(v[[2, 3]]).all()


def test_extrapolate_updates_only_the_given_rows():
    x0, v0 = np.zeros((5, 2)), np.ones((5, 2))
    xh, vh = np.full((5, 2), 0.5), np.full((5, 2), 3.0)
    x, v = np.full((5, 2), np.nan), np.full((5, 2), np.nan)
    cpu.extrapolate(x0, v0, xh, vh, KINDS, x, v, np.array([0, 1]))
    np.testing.assert_array_equal(x[:2], 1.0)
    np.testing.assert_array_equal(v[0], [5.0, 5.0])  # 2 v_half - v0
    np.testing.assert_array_equal(v[1], [3.0, 3.0])  # a tracer keeps v_half
    assert np.isnan(x[2:]).all()


def test_gravity_for_the_given_fluid_rows():
    acc = np.zeros((5, 2))
    cpu.add_gravity(acc, KINDS, np.array([0.0, -9.81, 0.0]), np.array([2]))
    np.testing.assert_array_equal(acc[2], [0.0, -9.81])
    assert not np.any(np.delete(acc, 2, axis=0))


def test_density_shifting_over_every_row():
    rho = np.full(5, 1000.0)
    out = np.zeros(5)
    cpu.advance_density(rho, np.full(5, 8.0), KINDS, 0.5, out)
    np.testing.assert_array_equal(out, [1004.0, 1000.0, 1004.0, 1000.0, 1000.0])
    x = np.zeros((5, 2))
    cpu.apply_shifting(x, np.ones((5, 2)), KINDS, 0.125)
    np.testing.assert_array_equal(x[:, 0], [-0.125, 0.0, -0.125, 0.0, 0.0])


def test_step_limits_of_the_given_rows():
    v = np.array([[3.0, 4.0], [100.0, 0.0], [0.0, 1.0], [50.0, 0.0], [0.0, 0.0]])
    a = np.array([[0.0, 1.0], [100.0, 0.0], [6.0, 8.0], [50.0, 0.0], [0.0, 0.0]])
    rows = np.array([0, 2])  # the fluid rows; the fast tracer and wall are not listed
    assert cpu.step_limits(v, a, KINDS, rows) == (5.0, 10.0, True)
    a[2, 0] = np.nan
    vmax, _, finite = cpu.step_limits(v, a, KINDS, rows)
    assert vmax == 5.0 and finite is False
    assert cpu.step_limits(v, a, KINDS, np.array([0])) == (5.0, 1.0, True)


def test_wrap_and_check_returns_the_first_escaped_row():
    lower, upper, periodic = np.zeros(2), np.ones(2), np.array([True, False])
    x = np.array([[1.25, 0.5], [0.5, 0.5], [0.5, 2.0], [9.0, 9.0], [0.5, -1.0]])
    rows = np.array([0, 1, 2, 4])  # the moving rows
    assert cpu.wrap_and_check(x, KINDS, lower, upper, periodic, rows) == 2
    assert x[0, 0] == pytest.approx(0.25, abs=1e-15)  # wrapped on the way
    x[2, 1] = 0.5
    assert cpu.wrap_and_check(x, KINDS, lower, upper, periodic, rows) == 4
    x[4, 1] = 0.0
    assert cpu.wrap_and_check(x, KINDS, lower, upper, periodic, rows) == -1


def test_max_displacement_of_the_given_rows():
    x0 = np.zeros((5, 2))
    x1 = np.array([[0.3, 0.4], [0.0, 0.9], [0.1, 0.0], [5.0, 5.0], [0.0, 0.0]])
    periodic, length = np.array([False, True]), np.array([1.0, 1.0])
    # row 1 moved 0.9 up, i.e. 0.1 down through the periodic seam
    assert cpu.max_displacement(x0, x1, KINDS, periodic, length, np.array([0, 1, 2])) == \
        pytest.approx(0.5, rel=1e-15)
    assert cpu.max_displacement(x0, x1, KINDS, periodic, length, np.array([1, 2])) == \
        pytest.approx(0.1, rel=1e-14)
    x1[2, 0] = np.inf
    assert cpu.max_displacement(x0, x1, KINDS, periodic, length, np.array([2])) == math.inf


def test_pair_blocks_give_one_row_per_fluid_row_and_are_reused():
    rows = np.array([0, 2, 5])
    blocks = cpu.pair_blocks(rows, 7, 3, np.float64, continuity=True)
    assert blocks.acceleration.shape == blocks.xsph.shape == (cpu.PAIR_BLOCKS, 3, 3)
    assert blocks.drho.shape == blocks.density.shape == (cpu.PAIR_BLOCKS, 3)
    np.testing.assert_array_equal(blocks.rank, [0, -1, 1, -1, -1, 2, -1])
    again = cpu.pair_blocks(np.array([1, 2, 6]), 7, 3, np.float64, reuse=blocks,
                            continuity=True)
    assert again.acceleration is blocks.acceleration and again.rank is blocks.rank
    np.testing.assert_array_equal(again.rank, [-1, 0, 1, -1, -1, -1, 2])
    without = cpu.pair_blocks(rows, 7, 3, np.float64, layers=2, reuse=again)
    assert without.acceleration is not blocks.acceleration  # another shape: new arrays
    assert without.drho.shape == (2, 0)  # no density rate in the pass


def test_permute_reorders_and_copies():
    a, b = np.arange(4.0), np.arange(8).reshape(4, 2)
    pa, pb = cpu.permute(np.array([2, 0, 3, 1]), a, b)
    np.testing.assert_array_equal(pa, [2.0, 0.0, 3.0, 1.0])
    np.testing.assert_array_equal(pb, [[4, 5], [0, 1], [6, 7], [2, 3]])
    assert pb.flags.c_contiguous and not np.shares_memory(pb, b)


@pytest.fixture(scope="module")
def delta_state():
    """The disordered periodic state of 64 particles, its records, the delta scheme's
    continuity terms and the gathered ``(acceleration, xsph, drho)``."""
    s = developed_state("taylor_green_2d", seed=2)
    r = records(s)
    n, dim = s["position"].shape
    terms = PairTerms(0.1, 0.2, 1e-3, 0.3)
    continuity = ContinuityTerms(True, r["diffusion"], np.zeros(3))
    rows = np.arange(n)
    gathered = (np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n))
    cpu_gather.force_pass(r["particles"], r["kernel"], terms, r["neighbours"], *gathered[:2],
                          rows)
    cpu_gather.continuity_pass(r["particles"], r["fluid"], r["kernel"], r["diffusion"],
                               r["neighbours"], gathered[2], rows)
    return s, r, terms, continuity, gathered


def symmetric(delta_state, layers):
    s, r, terms, continuity, _ = delta_state
    n, dim = s["position"].shape
    rows = np.arange(n)
    blocks = cpu.pair_blocks(rows, n, dim, np.float64, layers=layers, continuity=True)
    rates = (np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n))
    cpu.force_pass(r["particles"], r["kernel"], terms, continuity, r["neighbours"], blocks,
                   rates, rows)
    return rates


def test_force_pass_equals_the_gather_with_any_number_of_layers(delta_state):
    gathered = delta_state[-1]
    for layers in (1, 3, cpu.PAIR_BLOCKS):
        for name, g, h in zip(("acceleration", "xsph", "drho"), gathered,
                              symmetric(delta_state, layers)):
            scale = np.abs(g).max()
            assert scale > 0.0, name
            np.testing.assert_allclose(h, g, rtol=0.0, atol=1e-13 * scale,
                                       err_msg=f"{name}, {layers} layers")


def test_force_pass_without_the_rate_leaves_no_rate(delta_state):
    s, r, terms, continuity, gathered = delta_state
    n, dim = s["position"].shape
    rows = np.arange(n)
    blocks = cpu.pair_blocks(rows, n, dim, np.float64)
    rates = (np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(0))
    cpu.force_pass(r["particles"], r["kernel"], terms, continuity._replace(enabled=False),
                   r["neighbours"], blocks, rates, rows)
    np.testing.assert_allclose(rates[0], gathered[0], rtol=0.0,
                               atol=1e-13 * np.abs(gathered[0]).max())
    assert blocks.drho.size == 0
