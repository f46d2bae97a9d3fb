"""flowstruct.gradients.search: a frame's neighbour search (the solver's list, in cell
order, memoised), its permutations and its working arrays, against a brute-force search."""

import numpy as np
import pytest

from _gradient_frames import geometry, h_of, lattice
from flowstruct.gradients import search
from flowstruct.gradients.neighbour_cache import NeighbourCache, Workspace
from solver.core.schema import KIND_FLUID, KIND_TRACER


def _brute_force(x, kind, radius):
    """Every fluid particle's neighbours within ``radius`` (self and tracers excluded)."""
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    near = (d < radius) & ~np.eye(len(x), dtype=bool) & (kind[None] != KIND_TRACER)
    return {a: set(np.flatnonzero(near[a])) for a in np.flatnonzero(kind == KIND_FLUID)}


@pytest.mark.parametrize("dim,side", [(2, 12), (3, 6)])
def test_list_is_the_brute_force_one_in_cell_order(dim, side):
    x = lattice(dim, side, jitter=0.3, seed=dim)
    kind = np.zeros(len(x), np.int8)
    kind[::7] = KIND_TRACER
    volume = np.ones(len(x))
    found, swept = search._neighbours(x, kind, volume, geometry(dim), cache=NeighbourCache())
    assert not swept
    np.testing.assert_array_equal(found.order[found.inverse], np.arange(len(x)))
    np.testing.assert_array_equal(found.position, x[found.order])  # cell order
    expected = _brute_force(x, kind, 2 * h_of(dim))
    for a, b_set in expected.items():
        row = found.inverse[a]
        listed = found.order[found.nbr[row, :found.count[row]]]
        assert set(listed) == b_set
    # Cells ascend along the sorted particles (the sort is by cell).
    frame = search._sort(x.copy(), kind.copy(), np.zeros(len(x), bool), geometry(dim))
    assert np.all(np.diff(frame.cells.cell) >= 0)


def test_memoised_and_a_sweep_runs_only_on_a_miss():
    x = lattice(2, 10, jitter=0.2)
    kind = np.zeros(len(x), np.int8)
    cache = NeighbourCache()
    calls = []

    def sweep(frame, nbr):
        calls.append(nbr.shape)
        from solver.core.neighbours import build_neighbour_list
        return build_neighbour_list(frame.position, frame.kind, None, frame.cells,
                                    frame.kernel.support, nbr)

    first, swept = search._neighbours(x, kind, np.ones(len(x)), geometry(2), cache, sweep)
    again, swept_again = search._neighbours(x, kind, np.ones(len(x)), geometry(2), cache, sweep)
    assert swept and not swept_again and again is first and len(calls) == 1


def test_absent_particles_are_nobodys_neighbour():
    x = lattice(2, 8)
    x[3] = np.nan
    volume = np.ones(len(x))
    volume[5] = np.nan
    found, _ = search._neighbours(x, np.zeros(len(x), np.int8), volume, geometry(2),
                                  cache=NeighbourCache())
    gone = found.inverse[[3, 5]]
    assert (found.kind[gone] == search._ABSENT).all()
    for a in range(len(x)):
        assert not np.isin(gone, found.nbr[a, :found.count[a]]).any()


def test_to_cells_and_back_round_trip():
    rng = np.random.default_rng(0)
    order = rng.permutation(50)
    values = rng.normal(size=(50, 3, 3)).astype(np.float32)
    cells = search._to_cells(values, order)
    assert cells.dtype == np.float64 and cells.flags.c_contiguous
    np.testing.assert_array_equal(cells, values[order])
    out = np.empty((50, 3, 3))
    assert search._to_cells(values, order, out=out) is out
    inverse = search._inverse_permutation(order)
    np.testing.assert_array_equal(search._from_cells(cells, inverse), values)


def test_workspace_lends_arrays_back_and_keeps_a_few():
    ws = Workspace(keep=2)
    a = ws.take((4, 3), np.float64)
    ws.give(a)
    assert ws.take((4, 3), np.float64) is a  # reused
    assert ws.take((4, 3), np.float64) is not a  # lent out: a new one
    b, c, d = (ws.take((2,), np.bool_) for _ in range(3))
    ws.give(b, c, d, b)
    kept = {id(ws.take((2,), np.bool_)) for _ in range(3)}
    assert len(kept & {id(b), id(c), id(d)}) == 2  # at most ``keep`` of a shape kept
    ws.clear()
    assert ws.take((4, 3), np.float64).shape == (4, 3)
