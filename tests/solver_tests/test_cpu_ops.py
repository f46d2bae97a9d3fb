"""The CPU backend's StepperOps (solver.backends.cpu_ops.CpuOps), built by hand on 13
particles of every kind in a box periodic along x.

- memory: growing appends rows (zeros where :class:`NewRows` says nothing) and keeps the
  old ones; the host views are the arrays themselves;
- the cell sort puts the rows in cell order (stable, or by id within a cell), permutes the
  state together and copies it into the scratch buffers;
- the Verlet list is the brute-force one: who lists whom by kind (fluid lists fluid,
  walls and inlets; walls and tracers list fluid; inlets none), each fluid pair once in a
  half list, the capacity grown to fit; the rows the loops visit follow the kinds;
- the largest displacement, the pair count, the checks, and the passes against the CPU's
  parity mode (the same terms in another order: 1e-12 of each field's largest value).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.backends.cpu_gather import CpuGatherOps
from solver.backends.cpu_ops import CpuOps
from solver.backends.ops import SORTED_FIELDS, NewRows, OpsSetup, PassTerms
from solver.backends.passes import ContinuityTerms, FluidTerms, KernelTerms, PairTerms
from solver.core.neighbours import make_grid
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

F, W, T, I = KIND_FLUID, KIND_BOUNDARY, KIND_TRACER, KIND_INLET
LOWER, UPPER, PERIODIC = np.zeros(2), np.ones(2), np.array([True, False])
RADIUS, H = 0.3, 0.12  # the list's reach; the kernel's support 2h = 0.24 inside it
KINDS = np.array([F] * 9 + [W, W, T, I], dtype=np.int8)


def rows(seed=0, n_extra=0):
    rng = np.random.default_rng(seed)
    n = KINDS.size
    x = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0.15, 0.85, n)])
    x[KINDS == W, 1] = 0.05  # the walls along the bottom
    x[0] = [0.02, 0.5]  # a fluid pair across the periodic seam
    x[1] = [0.97, 0.55]
    ids = rng.permutation(n) + 100
    v = rng.uniform(-1, 1, (n, 2)) * (KINDS != W)[:, None]
    rho = 1000.0 + rng.uniform(-5, 5, n)
    return NewRows(ids, KINDS.copy(), x, v, np.full(n, 0.01), rho, np.zeros(n), np.zeros(n),
                   np.full(n, 10.0))


def ops_of(backend=CpuOps, dtype=np.float64, continuity=False, shifting=False, seed=0,
           radius=RADIUS):
    """The ops of :func:`rows` (``radius``: the list's reach; its cell grid fits it)."""
    grid = make_grid(LOWER, UPPER, PERIODIC, radius)
    setup = OpsSetup(2, dtype, grid, radius, 4, LOWER, UPPER, PERIODIC, shifting, continuity,
                     False)
    return backend(setup, rows(seed))


def minimum_image(d):
    d = d.copy()
    d[..., 0] -= np.round(d[..., 0])  # period 1 along x
    return d


def brute_force_lists(x, kind, half):
    """Who lists whom within RADIUS (build_neighbour_list's rules), as sets."""
    lists = []
    for a in range(len(x)):
        r = np.hypot(*minimum_image(x - x[a]).T)
        near = set(np.flatnonzero((r < RADIUS) & (np.arange(len(x)) != a)))
        if kind[a] == F:
            listed = {b for b in near if kind[b] in (F, W, I)}
            if half:
                listed = {b for b in listed if kind[b] != F or b > a}
        elif kind[a] in (W, T):
            listed = {b for b in near if kind[b] == F}
        else:
            listed = set()
        lists.append(listed)
    return lists


# ---- memory ------------------------------------------------------------------------------


def test_grow_appends_rows_and_keeps_the_old():
    ops = ops_of(continuity=True)
    before = {name: getattr(ops, name).copy() for name in ("position", "ids", "drho")}
    ops.acceleration[:] = 3.0
    extra = rows(seed=1)
    extra = NewRows(*(np.asarray(f)[:2] for f in extra))
    ops.grow(extra)
    n = KINDS.size
    assert ops.position.shape == (n + 2, 2) and ops.drho.shape == (n + 2,)
    np.testing.assert_array_equal(ops.position[:n], before["position"])
    np.testing.assert_array_equal(ops.position[n:], extra.position)
    np.testing.assert_array_equal(ops.ids[n:], extra.ids)
    np.testing.assert_array_equal(ops.acceleration[:n], 3.0)
    assert not np.any(ops.acceleration[n:]) and not np.any(ops.drho[n:])
    assert ops.kind.dtype == np.int8 and ops.position.flags.c_contiguous


def test_host_views_are_the_arrays():
    ops = ops_of(dtype=np.float32)
    assert ops.host_ids() is ops.ids and ops.host_kind() is ops.kind
    assert ops.memory_info() is None
    g = np.array([0.0, -9.81, 0.0])
    assert ops.load_gravity(g) is g
    ops.set_kind(np.array([2, 3]), KIND_BOUNDARY)
    assert list(ops.kind[1:5]) == [F, W, W, F]
    x = ops.positions_of(np.array([4, 0]))
    assert x.dtype == np.float64
    np.testing.assert_array_equal(x, ops.position[[4, 0]].astype(np.float64))


# ---- the storage order --------------------------------------------------------------------


def cells_of(ops):
    g = ops.grid
    ij = np.floor((ops.position - g.lower[:2]) / g.cell_size[:2]).astype(int)
    return ij[:, 1] * g.ncell[0] + ij[:, 0]


@pytest.mark.parametrize("canonical", [False, True])
def test_the_cell_sort_orders_and_permutes_the_state(canonical):
    ops = ops_of()
    by_id = {name: dict(zip(ops.ids, getattr(ops, name).tolist())) for name in SORTED_FIELDS}
    old_row = {pid: row for row, pid in enumerate(ops.ids)}
    ops.sort_by_cell(canonical)
    cell = cells_of(ops)
    assert np.all(np.diff(cell) >= 0)
    for c in np.unique(cell):  # within a cell: id order, or the order before the sort
        key = ops.ids[cell == c] if canonical else [old_row[p] for p in ops.ids[cell == c]]
        assert list(key) == sorted(key)
    for name in SORTED_FIELDS:  # every field moved with its particle
        assert dict(zip(ops.ids, getattr(ops, name).tolist())) == by_id[name], name
    for buffer, state in (("x_half", "position"), ("x0", "position"), ("v_half", "velocity"),
                          ("v0", "velocity")):
        np.testing.assert_array_equal(getattr(ops, buffer), getattr(ops, state))
        assert getattr(ops, buffer) is not getattr(ops, state)


# ---- the neighbour list and the rows the loops visit ----------------------------------------


@pytest.mark.parametrize("shifting", [False, True])
def test_the_list_is_the_brute_force_one(shifting):
    """A half list without shifting (which gathers over the list), a full one with it."""
    ops = ops_of(shifting=shifting)
    ops.sort_by_cell(False)
    assert ops.half_list is not shifting
    ops.neighbours(ops.position)
    listed = [set(ops.nbr[a, :ops.count[a]]) for a in range(KINDS.size)]
    assert listed == brute_force_lists(ops.position, ops.kind, half=not shifting)
    assert ops.capacity >= ops.count.max() > 4  # grown from the setup's 4
    assert ops.list_origin is not ops.position
    np.testing.assert_array_equal(ops.list_origin, ops.position)
    np.testing.assert_array_equal(ops.fluid_rows, np.flatnonzero(ops.kind == F))
    np.testing.assert_array_equal(ops.moving_rows, np.flatnonzero(ops.kind != W))
    np.testing.assert_array_equal(ops.wall_rows, np.flatnonzero(ops.kind == W))
    np.testing.assert_array_equal(ops.active_wall_rows,
                                  np.flatnonzero((ops.kind == W) & (ops.count > 0)))
    assert ops.pair_blocks.rank[ops.fluid_rows].tolist() == list(range(9))


def test_displacement_and_pair_count():
    ops = ops_of()
    ops.sort_by_cell(False)
    x = ops.position
    ops.neighbours(x)
    moved = x.copy()
    fluid, wall = ops.fluid_rows[0], ops.wall_rows[0]
    moved[fluid, 1] += 0.04
    moved[wall, 1] += 1.0  # a wall never moves: not counted
    assert ops.max_displacement(moved) == pytest.approx(0.04, rel=1e-12)
    # pairs within 2h over the fluid rows: fluid pairs once (half list), fluid-wall/inlet
    d = np.hypot(*minimum_image(x[:, None] - x[None]).T)
    within = (d < 2 * H) & ~np.eye(KINDS.size, dtype=bool)
    k = ops.kind
    fluid_pairs = within[np.ix_(k == F, k == F)].sum() // 2
    others = within[np.ix_(k == F, (k == W) | (k == I))].sum()
    assert fluid_pairs > 0
    assert ops.pair_count(x, H) == fluid_pairs + others


def test_check_state_wraps_and_reduces():
    ops = ops_of()
    ops.sort_by_cell(False)
    ops.neighbours(ops.position)
    x = ops.position.copy()
    fluid = ops.fluid_rows
    x[fluid[2], 0] += 1.0  # wraps back onto its place
    ops.acceleration[fluid] = 1.0
    escaped, vmax, amax, finite = ops.check_state(x, ops.velocity)
    assert escaped == -1 and finite
    np.testing.assert_allclose(x[fluid[2]], ops.position[fluid[2]], atol=1e-15)
    assert vmax == pytest.approx(np.linalg.norm(ops.velocity[fluid], axis=1).max(), rel=1e-15)
    assert amax == pytest.approx(np.sqrt(2.0), rel=1e-15)
    x[fluid[4], 1] = 1.5  # out through the closed top
    assert ops.wrap_and_check(x) == fluid[4]


# ---- the passes, against the parity mode ----------------------------------------------------


def terms(enabled):
    kernel = KernelTerms(0, H, 7.0 / (4 * np.pi * H * H), 7.0 / (4 * np.pi * H**3))
    fluid = FluidTerms(1000.0, 1000.0 * 100 / 7, 7.0, 0.0, False, 10.0, 0.01 / 1000,
                       np.array([0.0, -9.81, 0.0]))
    diffusion = 0.1 * H * 10.0
    continuity = ContinuityTerms(enabled, diffusion if enabled else 0.0,
                                 -1000.0 / 100.0 * fluid.gravity)
    return PassTerms(fluid, kernel, PairTerms(0.1, 0.2, 1e-3, 0.3), continuity, diffusion)


def evaluate(ops, enabled):
    """The delta scheme's stages on ops (the rate fused or in its own pass)."""
    ops.sort_by_cell(True)
    x, v = ops.position, ops.velocity
    ops.neighbours(x)
    ops.summation_density(x, v, terms(enabled))
    ops.walls(x, v, terms(enabled))
    if not ops.fuses_continuity:
        ops.continuity(x, v, terms(enabled))
    ops.forces(x, v, terms(enabled))
    return ops


def test_the_passes_equal_the_parity_modes():
    default = evaluate(ops_of(continuity=True), True)
    gather = evaluate(ops_of(CpuGatherOps, continuity=True), False)
    np.testing.assert_array_equal(default.ids, gather.ids)
    assert default.wall_rows is default.active_wall_rows  # after the first wall pass
    rows = default.fluid_rows
    for name in ("density", "pressure", "acceleration", "xsph", "drho"):
        d, g = getattr(default, name)[rows], getattr(gather, name)[rows]
        scale = np.abs(g).max()
        assert scale > 0.0, name
        np.testing.assert_allclose(d, g, rtol=0.0, atol=1e-12 * scale, err_msg=name)


def test_forces_without_the_rate_leave_drho_alone():
    ops = ops_of(continuity=True)
    ops.drho[:] = 7.0
    evaluate(ops, False)
    np.testing.assert_array_equal(ops.drho, 7.0)
    assert np.any(ops.acceleration[ops.fluid_rows])
