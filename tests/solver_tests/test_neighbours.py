"""Cell-list neighbour search against a brute-force count (scipy's KD-tree)."""

import numba
import numpy as np
import pytest
from scipy.spatial import cKDTree

from solver.core.neighbours import (
    CellList,
    build_cells,
    fluid_prefix,
    make_grid,
    neighbour_list,
    neighbours_of,
)


def test_sorted_order_groups_cells():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, size=(500, 2))
    grid = make_grid([0, 0], [1, 1], [False, False], 0.1)
    cell, order, start = build_cells(x, grid)
    assert np.all(np.diff(cell[order]) >= 0)
    assert start[-1] == x.shape[0]
    for c in range(grid.total_cells):
        assert np.all(cell[order[start[c]:start[c + 1]]] == c)


def test_short_periodic_axis_is_refused():
    with pytest.raises(ValueError, match="periodic axis x"):
        make_grid([0, 0], [0.2, 1], [True, False], 0.1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
def test_neighbour_list_matches_kdtree(dim, periodic):
    # Fluid (kind 0) lists every fluid and boundary neighbour; boundary (kind 1) only fluid.
    from solver.core.neighbours import CellList, build_neighbour_list, fluid_prefix

    rng = np.random.default_rng(3)
    lower, upper = np.zeros(dim), np.array([1.0, 0.8, 0.6][:dim])
    n = 3000 if dim == 3 else 1500
    x = rng.uniform(lower, upper, size=(n, dim))
    kind = (rng.uniform(size=n) < 0.3).astype(np.int8)
    radius = 0.13
    grid = make_grid(lower, upper, [periodic] * dim, radius)
    cell, order, start = build_cells(x, grid)
    cells = CellList(cell, start, fluid_prefix(kind, cell, grid.total_cells), grid.ncell,
                     grid.periodic, grid.length)
    _, needed = build_neighbour_list(x, kind, order, cells, radius,
                                     np.empty((n, 9), np.int32))
    assert needed > 8  # too small on purpose: the list reports what it needs
    *_, nbr, count, capacity = neighbour_list(x, kind, grid, radius, capacity=8)
    assert capacity >= needed
    tree = cKDTree(x, boxsize=(upper - lower) if periodic else None)
    for a, expected in enumerate(tree.query_ball_point(x, radius - 1e-12)):
        expected = {b for b in expected if b != a and (kind[a] == 0 or kind[b] == 0)}
        assert set(nbr[a, :count[a]].tolist()) == expected


@pytest.mark.parametrize("dim", [2, 3])
def test_list_of_particles_in_cell_order_and_exactly_full(dim):
    # Particles already stored in cell order take the search's no-indirection path; and a
    # capacity equal to the largest count fills every row's last real slot, next to the
    # scratch column the branch-free candidate test writes into.
    rng = np.random.default_rng(4)
    upper = np.array([1.0, 0.8, 0.6][:dim])
    x = rng.uniform(0, upper, size=(2000, dim))
    kind = (rng.uniform(size=x.shape[0]) < 0.2).astype(np.int8)
    radius = 0.12
    grid = make_grid(np.zeros(dim), upper, [False] * dim, radius)
    _, order, _ = build_cells(x, grid)
    x, kind = x[order], kind[order]
    _, order2, _, nbr, count, capacity = neighbour_list(x, kind, grid, radius,
                                                        capacity=int(count_max(x, kind, radius)))
    assert np.array_equal(order2, np.arange(x.shape[0]))
    assert capacity == count.max() == count_max(x, kind, radius)
    tree = cKDTree(x)
    for a, expected in enumerate(tree.query_ball_point(x, radius - 1e-12)):
        expected = {b for b in expected if b != a and (kind[a] == 0 or kind[b] == 0)}
        assert set(nbr[a, :count[a]].tolist()) == expected


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("cell_order", [False, True])
def test_half_list_is_the_full_list_less_each_fluid_pairs_second_entry(dim, periodic,
                                                                        cell_order):
    # A half list keeps a fluid particle's fluid neighbours b > a only, in the full list's
    # order; its boundary rows and its fluid rows' boundary entries are the full list's.
    # In cell order the search skips the rows behind a particle that hold fluid alone; in
    # any other order it must not (their indices are then not lower).
    rng = np.random.default_rng(11)
    upper = np.array([1.0, 0.8, 0.6][:dim])
    x = rng.uniform(0, upper, size=(2500, dim))
    kind = np.where(rng.uniform(size=x.shape[0]) < 0.25, 1, 0).astype(np.int8)
    kind[x[:, 0] < 0.3] = 0  # a region of fluid alone, whose rows behind are skipped
    radius = 0.12
    grid = make_grid(np.zeros(dim), upper, [periodic] * dim, radius)
    if cell_order:
        _, order, _ = build_cells(x, grid)
        x, kind = x[order], kind[order]
    *_, nbr, count, _ = neighbour_list(x, kind, grid, radius, capacity=8)
    *_, half, half_count, _ = neighbour_list(x, kind, grid, radius, capacity=8, half=True)
    for a in range(x.shape[0]):
        full = nbr[a, :count[a]].tolist()
        if kind[a] == 0:
            full = [b for b in full if kind[b] != 0 or b > a]
        assert half[a, :half_count[a]].tolist() == full


def count_max(x, kind, radius):
    tree = cKDTree(x)
    return max(sum(1 for b in hits if b != a and (kind[a] == 0 or kind[b] == 0))
               for a, hits in enumerate(tree.query_ball_point(x, radius - 1e-12)))


@pytest.mark.parametrize("dim", [2, 3])
def test_shortest_periodic_axis_allowed(dim):
    # The shortest periodic axis make_grid accepts has 2 REACH + 1 cells: every cell of the
    # row around a particle is then visited once, with its own periodic shift.
    from solver.core.neighbours import REACH

    radius = 0.1
    length = (2 * REACH + 1) * radius / REACH + 0.01
    upper = np.array([length, 0.7, 0.6][:dim])
    grid = make_grid(np.zeros(dim), upper, [True] * dim, radius)
    assert grid.ncell[0] == 2 * REACH + 1
    rng = np.random.default_rng(6)
    x = rng.uniform(0, upper, size=(1500, dim))
    kind = np.zeros(x.shape[0], np.int8)
    *_, nbr, count, _ = neighbour_list(x, kind, grid, radius, capacity=16)
    tree = cKDTree(x, boxsize=upper)
    for a, expected in enumerate(tree.query_ball_point(x, radius - 1e-12)):
        assert set(nbr[a, :count[a]].tolist()) == set(expected) - {a}


@numba.njit
def _searched(position, kind, cells, radius, nbr):
    """Each particle's own search (neighbours_of, as the CUDA backend runs it), walls too."""
    count = np.zeros(position.shape[0], np.int32)
    for a in range(position.shape[0]):
        count[a] = neighbours_of(a, position, kind, None, cells, radius, nbr, None)
    return count


@pytest.mark.parametrize("dim", [2, 3])
def test_walls_lists_are_their_own_searches_entry_for_entry(dim):
    # The CPU lists a wall's fluid neighbours by transposing the fluid rows' wall entries
    # (transpose_wall_entries) instead of searching; with the particles in cell order and no
    # periodic axis the lists equal the searches' in order too, so the wall pass sums the
    # same terms in the same order as the CUDA backend's.
    rng = np.random.default_rng(7)
    upper = np.array([1.0, 0.8, 0.6][:dim])
    x = rng.uniform(0, upper, size=(2500, dim))
    kind = (rng.uniform(size=x.shape[0]) < 0.6).astype(np.int8)  # mostly walls
    radius = 0.12
    grid = make_grid(np.zeros(dim), upper, [False] * dim, radius)
    _, order, _ = build_cells(x, grid)
    x, kind = x[order], kind[order]
    cell, _, start, nbr, count, capacity = neighbour_list(x, kind, grid, radius, capacity=64)
    cells = CellList(cell, start, fluid_prefix(kind, cell, grid.total_cells), grid.ncell,
                     grid.periodic, grid.length)
    searched = np.empty_like(nbr)
    own = _searched(x, kind, cells, radius, searched)
    walls = np.flatnonzero(kind == 1)
    assert own[walls].max() <= capacity and count[walls].sum() > 10 * walls.size
    np.testing.assert_array_equal(count, own)
    for a in walls:
        np.testing.assert_array_equal(nbr[a, :count[a]], searched[a, :own[a]])


# -- the pairs API: point searches, the search box, the minimum image for numpy callers ------


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
def test_point_pairs_match_kdtree(dim, periodic):
    """Every particle within the radius of each point, periodic images included, and no
    other (scipy's periodic KD-tree as the reference); the capacity grows to fit."""
    from solver.core.neighbours import point_pairs, search_bounds, wrap_into_period

    rng = np.random.default_rng(dim)
    flags = np.array([periodic] + [False] * (dim - 1))
    x = rng.uniform(0, 1, size=(3000 if dim == 2 else 4000, dim))
    points = rng.uniform(-0.05, 1.05, size=(200, dim))
    radius = 0.12 if dim == 2 else 0.2
    lower, upper = search_bounds(np.vstack([x, points]), flags, radius,
                                 np.zeros(dim) if periodic else None,
                                 np.ones(dim) if periodic else None)
    points = wrap_into_period(points, lower, upper - lower, flags)
    grid = make_grid(lower, upper, flags, radius)
    pairs = point_pairs(points, x, grid, radius, capacity=4)
    box = np.where(flags, 1.0, 1e9) if periodic else None
    tree = cKDTree(x - (lower if periodic else 0.0), boxsize=box)
    for p in range(len(points)):
        expected = tree.query_ball_point(points[p] - (lower if periodic else 0.0), radius)
        assert sorted(pairs.index[p, :pairs.count[p]]) == sorted(expected)
    assert pairs.count.max() > 4  # the list was regrown


def test_search_bounds_cover_the_particles_and_keep_a_periodic_domain():
    from solver.core.neighbours import search_bounds

    x = np.array([[0.2, -0.5], [0.8, 2.0]])
    lower, upper = search_bounds(x, [True, False], 0.1, [0.0, 0.0], [1.0, 1.0])
    np.testing.assert_array_equal(lower, [0.0, -0.5])  # periodic: the period, as given
    np.testing.assert_array_equal(upper, [1.0, 2.0])  # walled: widened to the particles
    lower, upper = search_bounds(np.array([[0.3, 0.3]]), [False, False], 0.1)
    np.testing.assert_allclose(upper - lower, [0.1, 0.1], rtol=1e-15)  # empty extent: a radius


def test_minimum_image_array_is_the_scalar_formula():
    from solver.core.neighbours import minimum_image, minimum_image_array

    rng = np.random.default_rng(5)
    delta = rng.uniform(-3.0, 3.0, size=(50, 3))
    period = np.array([1.0, 0.0, 2.5])
    out = minimum_image_array(delta, period)
    expected = [[minimum_image(d[k], period[k] > 0, period[k]) for k in range(3)]
                for d in delta]
    np.testing.assert_array_equal(out, expected)
    assert np.all(np.abs(out[:, [0, 2]]) <= period[[0, 2]] / 2)
    np.testing.assert_array_equal(out[:, 1], delta[:, 1])


def test_periodic_tree_finds_images_across_a_periodic_axis_only():
    """The core's tree (the pairs API for any radius): a point near x = 0 sees its neighbour
    near x = 1 through the periodic axis x, never through the walled axis y."""
    from solver.core.neighbours import periodic_tree

    x = np.array([[0.02, 0.5], [0.98, 0.5], [0.5, 0.02], [0.5, 0.98], [np.nan, 0.0]])
    tree = periodic_tree(x, [1.0, 0.0])
    assert list(tree.index) == [0, 1, 2, 3]  # the NaN row is left out
    near = tree.tree.query_ball_point(tree.wrap(x[:4]), 0.1)
    assert sorted(tree.index[near[0]]) == [0, 1]
    assert sorted(tree.index[near[2]]) == [2]
