"""Velocity gradient tensor, invariants and flow classes (flowstruct.gradients.vgt, .invariants,
.classify): exactness on linear fields, invariants against eigenvalues, the constructed
topology cases in tests/data/reference, and lazy (dask) against eager evaluation."""

import warnings

import numpy as np
import pytest

import flowstruct
from flowstruct import (
    classify_flow,
    classify_topology,
    invariants,
    normalise_vgt,
    smooth_vgt,
    velocity_gradient,
)
from flowstruct.eulerian.classify import ROTATION, STRAIN
from solver.core.kernels import smoothing_length

RHO0 = 1000.0
DX = 0.1
NEIGHBOURS = {2: 24.0, 3: 55.0}
#: Lattice points per side: 20^2 and 11^3 leave a core more than 2 h from every edge.
SIDE = {2: 20, 3: 11}

#: Relative error allowed for the corrected method on linear fields (round-off).
EXACT = 1e-10
#: Relative error allowed for plain eq. 27 on the regular-lattice interior. Measured:
#: 1.2% (2D, h = 1.38 dx) and 1.1% (3D, h = 1.18 dx) for Wendland C2, the lattice moment
#: of the kernel gradient (solver.core.kernels.lattice_gradient_moment) with V = dx^d.
SPH_LATTICE = 0.02

from conftest import read_reference_csv


def lattice(dim, jitter=0.0, seed=0):
    n = SIDE[dim]
    axis = np.arange(n) * DX
    grid = np.meshgrid(*([axis] * dim), indexing="ij")
    x = np.stack([g.ravel() for g in grid], axis=1)
    if jitter:
        x = x + jitter * DX * np.random.default_rng(seed).uniform(-1.0, 1.0, x.shape)
    return x


def dataset(x, v, kind=None, **attrs):
    dim = x.shape[-1]
    h = smoothing_length(DX, NEIGHBOURS[dim], dim)
    density = np.full(x.shape[:-1], RHO0)
    return flowstruct.from_arrays(x, v, RHO0 * DX**dim, density, h, kind=kind, **attrs)


def interior(x, h):
    """Particles more than 2 h (one kernel support) from the block's faces."""
    return np.all((x > x.min(axis=0) + 2 * h) & (x < x.max(axis=0) - 2 * h), axis=1)


def linear_fields(dim):
    w, s, g, c = 1.3, 0.7, 2.0, 0.4
    if dim == 2:
        return {
            "rotation": [[0, -w], [w, 0]],
            "strain": [[s, 0], [0, -s]],
            "shear": [[0, g], [0, 0]],
            "dilatation": [[c, 0], [0, c]],
        }
    return {
        "rotation": [[0, -w, 0.5], [w, 0, -0.2], [-0.5, 0.2, 0]],
        "strain": [[s, 0, 0], [0, -0.3, 0], [0, 0, -0.4]],
        "shear": [[0, g, 0], [0, 0, 0], [0, 0, 0]],
        "dilatation": [[c, 0, 0], [0, c, 0], [0, 0, c]],
    }


CASES = [(dim, field) for dim in (2, 3) for field in linear_fields(dim)]


def frame_vgt(x, G, method, jitter=0.0, **kwargs):
    v = x @ np.asarray(G, dtype=float).T + 0.25  # a uniform drift must not matter
    ds = dataset(x, v)
    A = velocity_gradient(ds.isel(time=0), method=method, **kwargs)
    return A, ds.attrs["smoothing_length"]


# -- the VGT on linear fields -------------------------------------------------------------


@pytest.mark.parametrize("jitter", [0.0, 0.25], ids=["lattice", "jittered"])
@pytest.mark.parametrize("dim,field", CASES)
def test_corrected_exact_for_linear_fields(dim, field, jitter):
    G = np.asarray(linear_fields(dim)[field], dtype=float)
    x = lattice(dim, jitter)
    A, h = frame_vgt(x, G, "corrected")
    assert A.dims == ("particle", "i", "j")
    assert list(A.i.values) == list("xyz"[:dim]) == list(A.j.values)
    assert A.attrs["units"] == "s-1" and A.attrs["long_name"]
    core = interior(x, h)
    assert core.sum() >= 100
    err = np.abs(A.values[core] - G).max() / np.abs(G).max()
    assert err < EXACT, err
    # The correction is exact at every valid particle, not only in the core.
    valid = A.vgt_valid.values
    assert valid[core].all()
    err_all = np.abs(A.values[valid] - G).max() / np.abs(G).max()
    assert err_all < 1e-8, err_all


@pytest.mark.parametrize("dim,field", CASES)
def test_sph_estimate_on_regular_lattice(dim, field):
    G = np.asarray(linear_fields(dim)[field], dtype=float)
    x = lattice(dim)
    A, h = frame_vgt(x, G, "sph")
    assert A.attrs["method"] == "sph"
    core = interior(x, h)
    err = np.abs(A.values[core] - G).max() / np.abs(G).max()
    assert err < SPH_LATTICE, err
    # ... but it is not exact: eq. 27 underestimates by the lattice gradient moment.
    assert err > 1e-4


def test_sph_is_eq27_by_hand():
    """A brute-force O(N^2) evaluation of eq. 27 agrees with the neighbour-list loops."""
    from solver.core.kernels import KernelConstants

    x = lattice(2, jitter=0.3, seed=3)
    rng = np.random.default_rng(4)
    v = rng.normal(size=x.shape)
    ds = dataset(x, v)
    A = velocity_gradient(ds.isel(time=0), method="sph").values
    k = KernelConstants("wendland_c2", ds.attrs["smoothing_length"], 2)
    vol = DX**2  # m / rho
    d = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        grad = np.where(r[..., None] > 0, k.gradient_magnitude(r)[..., None] * d / r[..., None], 0)
    dv = v[None, :, :] - v[:, None, :]
    expected = vol * np.einsum("abi,abj->aij", dv, grad)
    assert np.allclose(A, expected, rtol=1e-12, atol=1e-12)


def test_kinds_boundary_and_tracers():
    """Walls are neighbours (by default), tracers never; only fluid particles get a VGT."""
    dim = 2
    G = np.asarray(linear_fields(2)["shear"], dtype=float)
    x = lattice(dim)
    h = smoothing_length(DX, NEIGHBOURS[dim], dim)
    v = x @ G.T
    kind = np.zeros(len(x), dtype=np.int8)
    kind[~interior(x, 0.5 * DX)] = 1  # outer ring of walls
    tracers = np.random.default_rng(5).uniform(0.5, 1.4, (30, dim))
    x_all = np.vstack([x, tracers])
    v_all = np.vstack([v, np.full((30, dim), 1e3)])  # absurd tracer velocities
    kind_all = np.concatenate([kind, np.full(30, 2, dtype=np.int8)])
    ds = dataset(x_all, v_all, kind=kind_all).isel(time=0)
    A = velocity_gradient(ds)
    fluid = kind_all == 0
    assert np.isnan(A.values[~fluid]).all()
    assert not A.vgt_valid.values[~fluid].any()
    # Wall particles carry the linear field here, so the estimate stays exact next to them.
    assert np.abs(A.values[fluid] - G).max() < EXACT * np.abs(G).max()
    # Without the walls, the near-wall particles see a truncated kernel: still exact with the
    # correction (it only needs a well-conditioned M), but plain eq. 27 changes there.
    sph_with = velocity_gradient(ds, method="sph").values[fluid]
    sph_without = velocity_gradient(ds, method="sph", include_boundary=False).values[fluid]
    near_wall = ~interior(x[kind == 0], 2 * h)
    assert np.abs(sph_with - sph_without)[near_wall].max() > 0.1
    assert np.abs(sph_with - sph_without)[~near_wall].max() == 0.0


def test_ill_conditioned_falls_back_and_flags():
    """A line of particles in 2D (M has rank 1) and an isolated particle are flagged and get
    eq. 27 instead; the rest of the block is unaffected."""
    x = lattice(2)
    line = np.stack([np.linspace(5.0, 5.5, 6), np.full(6, 5.0)], axis=1)
    lonely = np.array([[9.0, 9.0]])
    x_all = np.vstack([x, line, lonely])
    G = np.asarray(linear_fields(2)["rotation"], dtype=float)
    v = x_all @ G.T
    ds = dataset(x_all, v).isel(time=0)
    A = velocity_gradient(ds)
    sph = velocity_gradient(ds, method="sph")
    flagged = ~A.vgt_valid.values
    assert flagged[len(x):].all()
    assert not flagged[:len(x)].any()
    assert np.isfinite(A.values).all()
    np.testing.assert_array_equal(A.values[flagged], sph.values[flagged])
    assert np.abs(A.values[-1]).max() == 0.0  # no neighbours: a zero estimate, flagged


def test_absent_particles_are_ignored():
    """Particles absent from a frame (NaN position and density) get NaN and are nobody's
    neighbour."""
    x = lattice(2, jitter=0.2, seed=8)
    G = np.asarray(linear_fields(2)["shear"], dtype=float)
    ds = dataset(x, x @ G.T).isel(time=0)
    ref = velocity_gradient(ds).values
    gone = [5, 210]
    ds["position"][gone] = np.nan
    ds["velocity"][gone] = np.nan
    ds["density"][gone] = np.nan
    A = velocity_gradient(ds)
    assert np.isnan(A.values[gone]).all() and not A.vgt_valid.values[gone].any()
    keep = np.setdiff1d(np.arange(len(x)), gone)
    assert np.isfinite(A.values[keep]).all()
    # Still exact: the correction does not need the missing neighbours.
    assert np.abs(A.values[keep] - G).max() < EXACT * np.abs(G).max()
    assert not np.array_equal(A.values[keep], ref[keep])  # ... which did change the sums


def test_periodic_domain():
    """With the periodic attributes, particles at the faces have full neighbourhoods."""
    n = 20
    L = n * DX
    axis = (np.arange(n) + 0.5) * DX
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel()], axis=1)
    k = 2 * np.pi / L
    v = np.stack([np.sin(k * x[:, 1]), np.zeros(len(x))], axis=1)
    ds = dataset(x, v, periodic=np.array([1, 1]), domain_lower=np.array([0.0, 0.0]),
                 domain_upper=np.array([L, L])).isel(time=0)
    A = velocity_gradient(ds).values
    exact = k * np.cos(k * x[:, 1])
    err = np.abs(A[:, 0, 1] - exact)
    # The sine's curvature across the kernel, not round-off: measured 2.6% of k (k h = 0.43).
    assert err.max() < 0.04 * k
    # Translation invariance: the error depends on y only, not on how close x is to a face.
    by_row = err.reshape(n, n)
    assert np.ptp(by_row, axis=0).max() < 1e-10 * k
    assert A[:, 1].max() == 0.0 and np.abs(A[:, 0, 0]).max() < 1e-10 * k


# -- smoothing (eq. 28) and normalisation (eq. 29) -----------------------------------------


def test_recycled_neighbour_lists_give_the_same_results():
    # Frames evicted from the neighbour cache hand their list memory to the next search;
    # the results must not depend on that, and a list a caller still holds is never
    # handed on (it would be overwritten under the caller).
    from flowstruct.gradients import search

    rng = np.random.default_rng(5)
    x = lattice(3, jitter=0.25)
    v = rng.normal(size=x.shape)
    frames = [dataset(x + k * 1e-9, v).isel(time=0) for k in range(3)]
    search.NEIGHBOUR_CACHE.clear()
    first = velocity_gradient(frames[0]).values
    held = search.NEIGHBOUR_CACHE.newest().nbr
    held_copy = held.copy()
    for ds in frames[1:] * 2:  # frame 0 is evicted while its list is held, then others
        velocity_gradient(ds)
        assert search.NEIGHBOUR_CACHE.spare() is not held
    np.testing.assert_array_equal(held, held_copy)  # not overwritten by later searches
    del held
    # A view of a list keeps it as reachable as the list itself: frame 2's (the newest).
    view = search.NEIGHBOUR_CACHE.newest().nbr[::2]
    view_copy = view.copy()
    velocity_gradient(frames[0])  # evicts frame 1's list, unheld: the spare
    velocity_gradient(frames[1])  # fills that spare; evicts frame 2's, held by the view
    assert search.NEIGHBOUR_CACHE.spare() is not view.base
    velocity_gradient(frames[2])  # a miss, with no spare to overwrite the view's list
    np.testing.assert_array_equal(view, view_copy)
    del view
    for ds in frames * 2:  # every search a miss that evicts an unheld list
        velocity_gradient(ds)
    assert search.NEIGHBOUR_CACHE.spare() is not None  # recycling did happen
    np.testing.assert_array_equal(velocity_gradient(frames[0]).values, first)


def test_smooth_vgt_linear_field_and_jacobi_order():
    x = lattice(2, jitter=0.2, seed=1)
    G = np.asarray(linear_fields(2)["strain"], dtype=float)
    ds = dataset(x, x @ G.T).isel(time=0)
    A = velocity_gradient(ds)
    S = smooth_vgt(A, ds, eps_A=0.5, iterations=3)
    assert S.dims == A.dims and S.attrs["smoothing_eps_A"] == 0.5
    np.testing.assert_array_equal(S.vgt_valid.values, A.vgt_valid.values)
    # A uniform tensor field is a fixed point of eq. 28.
    assert np.abs(S.values - G).max() < 1e-9
    # Jacobi style: the result does not depend on the order of the particles.
    rng = np.random.default_rng(2)
    v = rng.normal(size=x.shape)
    ds2 = dataset(x, v).isel(time=0)
    A2 = velocity_gradient(ds2)
    S2 = smooth_vgt(A2, ds2, eps_A=0.7, iterations=2)
    perm = rng.permutation(len(x))
    ds3 = ds2.isel(particle=perm)
    S3 = smooth_vgt(velocity_gradient(ds3), ds3, eps_A=0.7, iterations=2)
    np.testing.assert_allclose(S3.values, S2.values[perm], rtol=1e-12, atol=1e-12)
    # One step by hand at one particle.
    from solver.core.kernels import KernelConstants

    k = KernelConstants("wendland_c2", ds2.attrs["smoothing_length"], 2)
    S1 = smooth_vgt(A2, ds2, eps_A=0.7).values
    a = 150
    w = k.value(np.linalg.norm(x - x[a], axis=1))
    expected = A2.values[a] + 0.7 * np.einsum("b,bij->ij", DX**2 * w, A2.values - A2.values[a])
    np.testing.assert_allclose(S1[a], expected, rtol=1e-12)
    # Smoothing reduces the spread of a noisy field.
    assert float(S2.std()) < float(A2.std())


def test_normalise_vgt():
    x = lattice(2)
    rng = np.random.default_rng(7)
    v = rng.normal(size=x.shape)
    ds = dataset(x, v).isel(time=0)
    A = velocity_gradient(ds)
    A[0] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 RuntimeWarning
        N = normalise_vgt(A)
    norm = np.sqrt((N.values**2).sum(axis=(1, 2)))
    ok = N.vgt_normalised.values
    assert not ok[0] and np.isnan(N.values[0]).all()
    assert ok[1:].all()
    np.testing.assert_allclose(norm[1:], 1.0, rtol=1e-12)
    assert np.nanmax(np.abs(N.values)) <= 1.0
    assert N.attrs["units"] == "1"


# -- invariants against eigenvalues --------------------------------------------------------


def random_tensors(dim, n=3000, seed=11):
    import xarray as xr

    a = np.random.default_rng(seed).normal(size=(n, dim, dim))
    labels = list("xyz"[:dim])
    return a, xr.DataArray(a, dims=("sample", "i", "j"), coords={"i": labels, "j": labels},
                           attrs={"units": "s-1"})


@pytest.mark.parametrize("dim", [2, 3])
def test_invariants_are_characteristic_coefficients(dim):
    a, A = random_tensors(dim)
    inv = invariants(A)
    eig = np.linalg.eigvals(a)
    coeffs = np.array([np.poly(e) for e in eig]).real  # [1, P, Q(, R)]
    names = ["P", "Q", "R"][:dim]
    for k, name in enumerate(names, start=1):
        np.testing.assert_allclose(inv[name].values, coeffs[:, k], rtol=1e-9, atol=1e-9)
    complex_pair = np.abs(eig.imag).max(axis=1) > 1e-9
    delta = inv["Delta"].values
    scale = np.abs(a).max(axis=(1, 2)) ** (6 if dim == 3 else 2)  # units of Delta
    clear = np.abs(delta) > 1e-6 * scale  # away from Delta ~ 0
    assert clear.mean() > 0.95
    if dim == 3:  # eq. 20: Delta > 0 exactly where a complex pair exists
        np.testing.assert_array_equal((delta > 0)[clear], complex_pair[clear])
    else:  # eq. 8: a complex pair where Delta_2D < 0 (docs/method.md §3)
        np.testing.assert_array_equal((delta < 0)[clear], complex_pair[clear])
    # Both regimes are represented.
    assert 0.1 < complex_pair.mean() < 0.9
    # eq. 21 (3D): Q > P^2/3 implies Delta > 0.
    if dim == 3:
        P, Q = inv["P"].values, inv["Q"].values
        assert (delta[Q > P**2 / 3] > 0).all()
    for name in inv.data_vars:
        assert inv[name].attrs["units"] and inv[name].attrs["long_name"]


@pytest.mark.parametrize("dim", [2, 3])
def test_incompressible_forms(dim):
    a, A = random_tensors(dim, n=500, seed=12)
    traceless = A - (np.trace(a, axis1=1, axis2=2) / dim)[:, None, None] * np.eye(dim)
    full = invariants(traceless)
    inc = invariants(traceless, compressible=False)
    for name in full.data_vars:
        np.testing.assert_allclose(inc[name].values, full[name].values, rtol=1e-9, atol=1e-9)
    assert (inc["P"] == 0).all()
    # With a trace, the incompressible forms ignore it (P = 0, Q = -tr(AA)/2).
    inc_raw = invariants(A, compressible=False)
    assert (inc_raw["P"] == 0).all()
    if dim == 3:
        tr_aa = np.einsum("nij,nji->n", a, a)
        np.testing.assert_allclose(inc_raw["Q"].values, -0.5 * tr_aa, rtol=1e-12)
        q, r = inc_raw["Q"].values, inc_raw["R"].values
        np.testing.assert_allclose(inc_raw["Delta"].values, (q / 3) ** 3 + (r / 2) ** 2,
                                   rtol=1e-12)


# -- classification --------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_rotation_and_strain_classes_from_particles(dim):
    x = lattice(dim)
    for field, expected in (("rotation", ROTATION), ("strain", STRAIN)):
        G = np.asarray(linear_fields(dim)[field], dtype=float)
        ds = dataset(x, x @ G.T).isel(time=0)
        cls = ds.flowstruct.classify_flow()
        assert cls.dtype == np.int8
        assert (cls.values == expected).all(), (field, np.unique(cls.values))
        meanings = cls.attrs["flag_meanings"].split()
        assert len(meanings) == len(cls.attrs["flag_values"])
        assert meanings[list(cls.attrs["flag_values"]).index(expected)] == (
            "rotation_dominated" if field == "rotation" else "strain_dominated")


def test_classes_2d_by_hand():
    """Solid rotation and pure strain in 2D, and the paper's sign error (docs/method.md §3)."""
    import xarray as xr

    w, s = 2.0, 1.5
    a = np.array([[[0, -w], [w, 0]], [[s, 0], [0, -s]], [[np.nan, 0], [0, 0]]])
    A = xr.DataArray(a, dims=("n", "i", "j"), coords={"i": ["x", "y"], "j": ["x", "y"]})
    inv = invariants(A)
    assert inv["P"].values[0] == 0 and inv["Q"].values[0] == w**2
    assert inv["Delta"].values[0] == -4 * w**2  # complex pair where Delta_2D < 0
    assert inv["Delta"].values[1] == 4 * s**2
    np.testing.assert_array_equal(classify_flow(inv).values, [ROTATION, STRAIN, -1])
    topo = classify_topology(inv)
    meanings = dict(zip(topo.attrs["flag_values"].tolist(), topo.attrs["flag_meanings"].split()))
    assert [meanings[c] for c in topo.values] == ["sector_boundary", "saddle", "undefined"]


def eigen_sector_3d(eig):
    """Table I sector from the eigenvalues themselves (not from the invariants)."""
    if np.abs(eig.imag).max() > 1e-12:
        pair = eig[np.argmax(eig.imag)]
        real = eig[np.argmin(np.abs(eig.imag))].real
        if pair.real > 0:
            return 1 if real < 0 else 7  # UF/C, UF/S
        return 4 if real > 0 else 5  # SF/S, SF/C
    npos = int((eig.real > 0).sum())
    return {0: 6, 1: 3, 2: 2, 3: 8}[npos]


def eigen_topology_2d(eig):
    if np.abs(eig.imag).max() > 1e-12:
        return 1 if eig.real[0] > 0 else 2
    npos = int((eig.real > 0).sum())
    return {0: 4, 1: 5, 2: 3}[npos]


@pytest.mark.parametrize("dim", [2, 3])
def test_topology_sectors_against_eigenvalues(dim):
    a, A = random_tensors(dim, n=3000, seed=21)
    topo = classify_topology(invariants(A)).values
    eig = np.linalg.eigvals(a)
    expected = np.array([(eigen_sector_3d if dim == 3 else eigen_topology_2d)(e) for e in eig])
    # Away from the sector boundaries (eigenvalues or their real parts near 0, Delta ~ 0).
    delta = invariants(A)["Delta"].values
    scale = np.abs(a).max(axis=(1, 2)) ** (6 if dim == 3 else 2)
    margin = (np.abs(eig.real).min(axis=1) > 1e-6) & (np.abs(delta) > 1e-6 * scale)
    np.testing.assert_array_equal(topo[margin], expected[margin])
    assert set(np.unique(topo)) == set(range(1, 9 if dim == 3 else 6))


def parse_eigenvalues(text):
    """'-0.5+-2.0i; 1.0' -> [-0.5+2j, -0.5-2j, 1.0]."""
    out = []
    for part in text.split(";"):
        part = part.strip()
        if "+-" in part:
            re_, im = part.rstrip("i").split("+-")
            out += [complex(float(re_), float(im)), complex(float(re_), -float(im))]
        else:
            out.append(complex(float(part)))
    return np.array(out)


def test_reference_topology_cases():
    import xarray as xr

    d = read_reference_csv("vgt_topology_cases.csv")
    a = np.stack([[[row[f"A{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)] for row in d])
    A = xr.DataArray(a, dims=("case", "i", "j"),
                     coords={"i": ["x", "y", "z"], "j": ["x", "y", "z"]})
    inv = invariants(A)
    # The file's numbers have 12 significant digits.
    np.testing.assert_allclose(inv["P"].values, d["P"], atol=1e-9)
    np.testing.assert_allclose(inv["Q"].values, d["Q"], atol=1e-9)
    np.testing.assert_allclose(inv["R"].values, d["R"], atol=1e-9)
    # Its Delta3 is 108 x eq. 20.
    np.testing.assert_allclose(108 * inv["Delta"].values, d["Delta3"], rtol=1e-8, atol=1e-9)
    np.testing.assert_array_equal(np.sign(inv["Delta"].values), np.sign(d["Delta3"]))
    # The listed eigenvalues give the same P, Q, R (characteristic polynomial).
    for row, p, q, r in zip(d, inv["P"].values, inv["Q"].values, inv["R"].values):
        coeffs = np.poly(parse_eigenvalues(row["eigenvalues"])).real
        np.testing.assert_allclose(coeffs[1:], [p, q, r], atol=1e-9)
    # Topology labels: 'SF/S' etc. are the words of flag_meanings after the sector number.
    topo = classify_topology(inv)
    meanings = dict(zip(topo.attrs["flag_values"].tolist(), topo.attrs["flag_meanings"].split()))
    got = [meanings[c].split("_", 1)[1].replace("_", "/") for c in topo.values]
    assert got == list(d["topology"])
    # Fig. 9 classes: every focus here has Q > P^2/3 or not; every node/saddle is strain.
    cls = classify_flow(inv).values
    assert (cls[d["Delta3"] < 0] == STRAIN).all()
    rot = d["Q"] > d["P"] ** 2 / 3
    assert (cls[rot] == ROTATION).all() and rot.sum() >= 6


# -- histories: time loop, lazy against eager ------------------------------------------------


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    import solver

    out = tmp_path_factory.mktemp("vgt") / "dam_break_2d.nc"
    scene = solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.02, output_interval=0.01)
    solver.run(scene, out, progress=False)
    return out


def test_lazy_equals_eager_on_solver_history(history):
    import dask.array as da

    eager = flowstruct.open_history(history)
    A = velocity_gradient(eager)
    assert A.dims == ("time", "particle", "i", "j") and A.sizes["time"] == 3
    assert A.vgt_valid.dims == ("time", "particle")
    S = smooth_vgt(A, eager, eps_A=0.5, iterations=2)
    inv = invariants(normalise_vgt(S))
    cls = classify_flow(inv)

    lazy = flowstruct.open_history(history, chunks={"time": 1})
    try:
        A_l = velocity_gradient(lazy)
        assert isinstance(A_l.data, da.Array)  # nothing computed yet
        S_l = smooth_vgt(A_l, lazy, eps_A=0.5, iterations=2)
        inv_l = invariants(normalise_vgt(S_l))
        cls_l = classify_flow(inv_l)
        assert isinstance(cls_l.data, da.Array)
        np.testing.assert_array_equal(A_l.values, A.values)
        np.testing.assert_array_equal(A_l.vgt_valid.values, A.vgt_valid.values)
        np.testing.assert_array_equal(S_l.values, S.values)
        np.testing.assert_array_equal(inv_l["Delta"].values, inv["Delta"].values)
        np.testing.assert_array_equal(cls_l.values, cls.values)
    finally:
        lazy.close()
    # One frame alone gives the same as that frame of the whole run.
    one = velocity_gradient(eager.isel(time=2))
    np.testing.assert_array_equal(one.values, A.isel(time=2).values)
    # Fluid particles get a VGT, walls do not; the fluid is moving by the last frame.
    fluid = eager.kind.values == 0
    assert np.isfinite(A.values[-1][fluid]).all() and np.isnan(A.values[-1][~fluid]).all()
    assert np.abs(A.values[-1][fluid]).max() > 0
    # The accessor is the same function.
    np.testing.assert_array_equal(eager.flowstruct.velocity_gradient().values, A.values)
