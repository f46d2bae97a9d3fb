"""flowstruct.gradients.gradient: one frame's eq. 27 VGT and its correction, by the fused
search-and-gradient sweep (a new frame) and by the sums over a memoised list: exact for solid
rotation and pure strain, and the two paths equal to the bit."""

import math

import numpy as np
import pytest

from _gradient_frames import FIELDS, arrays, geometry, h_of, interior, lattice
from flowstruct.gradients import gradient, search

#: Relative error allowed on linear fields (round-off of the 3x3 inverse and the sums).
EXACT = 1e-10


def _vgt(x, G, method="corrected", kind=None, geom=None):
    position, velocity, density, mass, kind = arrays(x, G, kind)
    return gradient._frame_vgt(position, velocity, density, mass, kind,
                               geometry=geom or geometry(x.shape[1]), method=method,
                               include_boundary=True, max_condition=math.inf,
                               min_determinant=0.0)


@pytest.mark.parametrize("field", ["rotation", "strain"])
@pytest.mark.parametrize("dim,side", [(2, 14), (3, 8)])
def test_exact_for_rotation_and_strain_both_paths(dim, side, field):
    G = np.asarray(FIELDS[dim][field])
    x = lattice(dim, side, jitter=0.25, seed=side)
    search.NEIGHBOUR_CACHE.clear()
    swept = _vgt(x, G)  # a new frame: the fused sweep
    listed = _vgt(x, G)  # the same frame again: the memoised list
    for A, valid in (swept, listed):
        core = interior(x, h_of(dim))
        assert valid[core].all() and core.sum() >= 8
        err = np.abs(A[valid] - G).max() / np.abs(G).max()
        assert err < EXACT, err
    np.testing.assert_array_equal(swept[0], listed[0])
    np.testing.assert_array_equal(swept[1], listed[1])


def test_walls_tracers_and_the_sph_method():
    x = lattice(2, 14, jitter=0.2)
    kind = np.where(x[:, 1] < 0.15, 1, 0).astype(np.int8)
    kind[::11] = 2
    G = FIELDS[2]["strain"]
    search.NEIGHBOUR_CACHE.clear()
    A, valid = _vgt(x, G, kind=kind)
    assert np.isnan(A[kind != 0]).all() and not valid[kind != 0].any()
    # Walls carry v = G x here, so the fluid next to them stays exact.
    np.testing.assert_allclose(A[valid], np.broadcast_to(G, A[valid].shape), atol=1e-10)
    sph, _ = _vgt(x, G, method="sph", kind=kind)
    core = interior(x, h_of(2)) & (kind == 0)
    # Eq. 27 alone is not exact (jitter and the tracers' holes): the correction is what
    # makes the corrected VGT exact; it flags the same particles.
    assert np.abs(sph[core] - G).max() > 1e-3
    assert np.isnan(sph[kind != 0]).all()


def test_crowded_particles_grow_the_list():
    """More neighbours than the list's first capacity (96 in 3D): the sweep reruns with a
    longer list and the result stays exact."""
    x = lattice(3, 7, jitter=0.2)
    G = np.asarray(FIELDS[3]["rotation"])
    rng = np.random.default_rng(3)
    crowd = 0.3 + 0.05 * rng.uniform(-1, 1, (150, 3))  # 150 particles within 0.05 of a point
    x = np.concatenate([x, crowd])
    search.NEIGHBOUR_CACHE.clear()
    A, valid = _vgt(x, G)
    found = search.NEIGHBOUR_CACHE.newest()
    assert found.nbr.shape[1] - 1 > 96 and found.count.max() > 96
    assert valid[-150:].all()
    np.testing.assert_allclose(A[valid], np.broadcast_to(G, A[valid].shape), atol=1e-9)
