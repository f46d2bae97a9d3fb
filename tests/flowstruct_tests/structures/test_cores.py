"""pick_core: candidate structures chosen from the Eulerian classification."""

import numpy as np
import pytest

import flowstruct
from flowstruct.structures.cores import pick_core

RHO0 = 1000.0


def _column_vortex(dx=0.06, rc=0.4, centre=(0.3, 0.1)):
    """A Lamb-Oseen vortex column (axis along z through ``centre``) on a 3D lattice.

    Rotation dominated inside the core; outside it the strain of the decaying swirl
    dominates (three real eigenvalues, Delta < 0).
    """
    axis = (np.arange(round(2.4 / dx)) + 0.5) * dx - 1.2
    zaxis = (np.arange(round(0.6 / dx)) + 0.5) * dx - 0.3
    X, Y, Z = np.meshgrid(axis, axis, zaxis, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    r2 = (x[:, 0] - centre[0]) ** 2 + (x[:, 1] - centre[1]) ** 2
    f = -np.expm1(-r2 / rc**2) / np.maximum(r2, 1e-300)
    f = np.where(r2 < 1e-12, 1.0 / rc**2, f)
    v = np.zeros_like(x)
    v[:, 0] = -f * (x[:, 1] - centre[1])
    v[:, 1] = f * (x[:, 0] - centre[0])
    h = 1.18 * dx
    return flowstruct.from_arrays(x, v, RHO0 * dx**3, np.full(len(x), RHO0), h), rc, centre


@pytest.fixture(scope="module")
def vortex():
    return _column_vortex()


def test_elliptic_core_is_on_the_vortex_axis(vortex):
    ds, _, centre = vortex
    core = pick_core(ds, "elliptic", eps_A=0.0)
    r = np.hypot(*(core.position.values[:2] - centre))
    # The local-mean rotation dominance peaks on the axis; one lattice spacing of
    # tolerance covers the lattice's discreteness (the axis is not on a lattice site).
    assert r < 0.06 + 1e-9, r
    assert core.attrs["structure"] == "elliptic" and int(core.candidates) > 0


def test_hyperbolic_core_is_outside_the_vortex_core(vortex):
    ds, rc, centre = vortex
    core = pick_core(ds, "hyperbolic", eps_A=0.5)
    r = np.hypot(*(core.structure_position.values[:2] - centre))
    assert r > rc, r


def test_upstream_moves_against_the_local_flow(vortex):
    ds = vortex[0]
    at = pick_core(ds, "hyperbolic", eps_A=0.0)
    up = pick_core(ds, "hyperbolic", eps_A=0.0, upstream=0.2)
    moved = up.position.values - at.structure_position.values
    row = int(np.flatnonzero(ds.particle.values == int(at.particle))[0])
    v = ds.velocity.isel(time=0).values[row]
    # Moved about 0.2 m, against the velocity there.
    assert 0.1 < np.linalg.norm(moved) < 0.3
    assert np.dot(moved, v) < 0.0


def test_no_candidate_is_a_clear_error():
    # Solid translation: A = 0 everywhere, nothing is rotation dominated.
    x = np.random.default_rng(0).uniform(0, 1, (2000, 3))
    ds = flowstruct.from_arrays(x, np.ones_like(x), RHO0 / 2000, np.full(2000, RHO0), 0.12)
    with pytest.raises(ValueError, match="no interior fluid particle is elliptic"):
        pick_core(ds, "elliptic")


def test_unknown_structure_is_refused(vortex):
    with pytest.raises(ValueError, match="structure must be one of"):
        pick_core(vortex[0], "saddle")


def _impinging_jet(dx=0.05, centre=(0.55, 0.45), width=0.25, strength=2.0):
    """An axisymmetric stagnation flow onto a floor (boundary particles below z = 0),
    confined to a Gaussian patch around ``centre``: v = s g (x - x0, y - y0, -2 z), the
    flow of a jet stopped by a wall. Its strain is largest on the axis."""
    axis = (np.arange(round(1.0 / dx)) + 0.5) * dx
    zaxis = (np.arange(round(0.5 / dx)) + 0.5) * dx
    X, Y, Z = np.meshgrid(axis, axis, zaxis, indexing="ij")
    fluid = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    Xw, Yw, Zw = np.meshgrid(axis, axis, -(np.arange(3) + 0.5) * dx, indexing="ij")
    wall = np.stack([Xw.ravel(), Yw.ravel(), Zw.ravel()], axis=1)
    x = np.concatenate([fluid, wall])
    rx, ry = x[:, 0] - centre[0], x[:, 1] - centre[1]
    g = strength * np.exp(-(rx**2 + ry**2) / width**2)
    v = np.stack([g * rx, g * ry, -2.0 * g * x[:, 2]], axis=1)
    v[len(fluid):] = 0.0
    kind = np.r_[np.zeros(len(fluid), np.int8), np.ones(len(wall), np.int8)]
    ds = flowstruct.from_arrays(x, v, RHO0 * dx**3, np.full(len(x), RHO0), 1.18 * dx,
                                kind=kind)
    return ds, centre


def test_hyperbolic_point_is_where_the_jet_meets_the_wall():
    ds, centre = _impinging_jet()
    core = pick_core(ds, "hyperbolic", eps_A=0.0, upstream=0.15)
    at = core.structure_position.values
    # On the jet's axis (within two spacings), just off the floor ...
    assert np.hypot(*(at[:2] - centre)) < 0.1 + 1e-9, at
    assert at[2] < 0.3
    # ... and the core is upstream of it: above, in the jet.
    assert core.position.values[2] > at[2] + 0.05
    assert "flowing onto a wall" in core.attrs["rule"]


def test_periodic_axis_has_no_free_surface_at_its_seam():
    # The column is uniform along its 10 z layers. A strict surface_fraction makes the open
    # top and bottom faces free surface (and their 2 h margin: 6 layers out); with z
    # periodic those layers have full neighbourhoods (minimum image) and every layer
    # competes alike.
    ds, _, centre = _column_vortex()
    open_core = pick_core(ds, "elliptic", eps_A=0.0, surface_fraction=0.95)
    periodic = ds.assign_attrs(periodic=[False, False, True], domain_lower=[-1.2, -1.2, -0.3],
                               domain_upper=[1.2, 1.2, 0.3])
    core = pick_core(periodic, "elliptic", eps_A=0.0, surface_fraction=0.95)
    assert int(core.candidates) == int(open_core.candidates) * 10 // 4
    assert np.hypot(*(core.position.values[:2] - centre)) < 0.1
