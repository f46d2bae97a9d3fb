"""Cell-list neighbour search against a brute-force count (scipy's KD-tree)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from solver.sph.neighbours import build_cells, make_grid, neighbour_list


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
    from solver.sph.neighbours import build_neighbour_list

    rng = np.random.default_rng(3)
    lower, upper = np.zeros(dim), np.array([1.0, 0.8, 0.6][:dim])
    n = 3000 if dim == 3 else 1500
    x = rng.uniform(lower, upper, size=(n, dim))
    kind = (rng.uniform(size=n) < 0.3).astype(np.int8)
    radius = 0.13
    grid = make_grid(lower, upper, [periodic] * dim, radius)
    cell, order, start = build_cells(x, grid)
    _, _, needed = build_neighbour_list(x, kind, cell, order, start, grid.ncell,
                                        grid.periodic, grid.length, radius, 8)
    assert needed > 8  # too small on purpose: the list reports what it needs
    *_, nbr, count, capacity = neighbour_list(x, kind, grid, radius, capacity=8)
    assert capacity >= needed
    tree = cKDTree(x, boxsize=(upper - lower) if periodic else None)
    for a, expected in enumerate(tree.query_ball_point(x, radius - 1e-12)):
        expected = {b for b in expected if b != a and (kind[a] == 0 or kind[b] == 0)}
        assert set(nbr[a, :count[a]].tolist()) == expected
