"""Extreme and degenerate input to the VGT chain (flowstruct.gradients.vgt, .invariants, .classify),
and the stable range of the smoothing (eq. 28).

Measured here (the numbers the assertions are built on):

* Eq. 28 on a periodic lattice (Wendland C2): the largest eps_A for which 50 Jacobi
  iterations do not amplify a checkerboard or white noise is 2.08/2.10 in 2D (24
  neighbours) and 2.05/2.08 in 3D (55), against the analytic ``2 / max_k S(k)`` of the
  highest (checkerboard) mode, 2.054 and 2.025; 2 % either side of the analytic limit the
  field shrinks by ~0.1 or grows by ~7 in 50 iterations. The convexity bound that
  ``smooth_vgt`` warns at, ``1 / max_a D_a``, is 1.398 (2D) and 1.308 (3D) there.
* float32: invariants of normalised (eq. 29) tensors computed in float32 have
  ``|Delta_32 - Delta_64|`` at most 3.4e-7 (2D) and 3.6e-9 (3D) (200,000 near-degenerate
  tensors each). classify_flow therefore differs from float64 only where
  ``|Delta| < 1e-6`` (2D) / ``1e-8`` (3D): on 400,000 random normal 3D matrices never
  (0 of 400,000, the smallest ``|Delta|/|A|^6`` there being 7e-11); on tensors built
  near the Delta = 0 surface (a near-double eigenvalue split by delta, log-uniform in
  [1e-7, 1e-1], then normalised) in 41 % (2D) / 28 % (3D) of them, all with
  ``|Delta| < 1e-6`` / ``1e-8``: below those, float32 is a coin flip (2D mostly rounds
  ``Delta`` to exactly 0, "neither").
"""

import warnings

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct import (
    classify_flow,
    classify_topology,
    invariants,
    normalise_vgt,
    smooth_vgt,
    velocity_gradient,
)
from flowstruct.eulerian.classify import NEITHER, UNDEFINED
from flowstruct.gradients.smoothing import LATTICE_STABLE_EPS_A
from solver.core.kernels import KernelConstants, smoothing_length

RHO0 = 1000.0
DX = 0.1
NEIGHBOURS = {2: 24.0, 3: 55.0}
SIDE = {2: 20, 3: 10}
G2 = np.array([[0.3, 1.0], [-0.5, 0.2]])


def lattice(dim, n=None, jitter=0.0, seed=0, dx=DX):
    n = n or SIDE[dim]
    axis = (np.arange(n) + 0.5) * dx
    x = np.stack([g.ravel() for g in np.meshgrid(*([axis] * dim), indexing="ij")], axis=1)
    if jitter:
        x = x + jitter * dx * np.random.default_rng(seed).uniform(-1.0, 1.0, x.shape)
    return x


def dataset(x, v, dx=DX, periodic=False, **kwargs):
    dim = x.shape[-1]
    h = smoothing_length(dx, NEIGHBOURS[dim], dim)
    if periodic:
        L = SIDE[dim] * dx
        kwargs.update(periodic=np.ones(dim, int), domain_lower=np.zeros(dim),
                      domain_upper=np.full(dim, L))
    n = x.shape[-2]
    ds = flowstruct.from_arrays(x, v, RHO0 * dx**dim, np.full(x.shape[:-1], RHO0), h, **kwargs)
    assert ds.sizes["particle"] == n
    return ds.isel(time=0) if x.ndim == 2 else ds


def tensor(a):
    dim = a.shape[-1]
    labels = list("xyz"[:dim])
    return xr.DataArray(a, dims=("particle", "i", "j"), coords={"i": labels, "j": labels},
                        attrs={"units": "s-1"})


def smooth_field(x):
    """A smooth non-linear velocity field, any dimension."""
    v = np.empty_like(x)
    for i in range(x.shape[1]):
        v[:, i] = np.sin(1.3 * x[:, (i + 1) % x.shape[1]] + 0.4 * i) + 0.2 * x[:, i] ** 2
    return v


# -- isolated, coincident, zero ------------------------------------------------------------------


@pytest.mark.parametrize("method", ["corrected", "sph"])
def test_isolated_particle(method):
    x = np.vstack([lattice(2), [[50.0, 50.0]]])
    ds = dataset(x, x @ G2.T)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 or singular-matrix warning
        A = velocity_gradient(ds, method=method)
        N = normalise_vgt(A)
    # No neighbours: eq. 27 is an empty sum, 0; the zero moment matrix flags it.
    assert (A.values[-1] == 0).all() and not A.vgt_valid.values[-1]
    assert A.vgt_valid.values[:-1].sum() > 300
    assert not N.vgt_normalised.values[-1] and np.isnan(N.values[-1]).all()
    assert classify_flow(invariants(N)).values[-1] == UNDEFINED


def test_coincident_particles():
    x = lattice(2, jitter=0.2, seed=1)
    twin = 150
    x = np.vstack([x, x[twin]])
    # A linear field: the correction stays exact at both copies (and everywhere valid).
    ds = dataset(x, x @ G2.T)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        A = velocity_gradient(ds)
    valid = A.vgt_valid.values
    assert valid[twin] and valid[-1]
    assert np.abs(A.values[valid] - G2).max() < 1e-10
    # Different velocities at the same point (a genuine discontinuity): finite, no
    # division by zero, and the same tensor at both copies up to the v_a difference.
    v = smooth_field(x)
    v[-1] += 1.0
    ds = dataset(x, v)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method in ("corrected", "sph"):
            A = velocity_gradient(ds, method=method)
            assert np.isfinite(A.values).all()
        S = smooth_vgt(A, ds, eps_A=0.5, iterations=3)
    assert np.isfinite(S.values).all()


def test_zero_tensor_everywhere():
    """Uniform velocity: A = 0 exactly; raw invariants 0 (classified 'neither', the
    Delta = 0 boundary); normalised tensors flagged, NaN invariants, 'undefined'."""
    for dim in (2, 3):
        x = lattice(dim, jitter=0.2, seed=2)
        ds = dataset(x, np.full_like(x, 0.7))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            A = velocity_gradient(ds)
            N = normalise_vgt(A)
            inv_raw, inv = invariants(A), invariants(N)
        assert (A.values == 0).all()
        assert not N.vgt_normalised.values.any() and np.isnan(N.values).all()
        for name in inv_raw.data_vars:
            assert (inv_raw[name].values == 0).all()
            assert np.isnan(inv[name].values).all()
        assert (classify_flow(inv_raw).values == NEITHER).all()
        assert (classify_flow(inv).values == UNDEFINED).all()
        topo = classify_topology(inv)
        meanings = dict(zip(topo.attrs["flag_values"].tolist(),
                            topo.attrs["flag_meanings"].split()))
        assert (topo.values == UNDEFINED).all() and meanings[UNDEFINED] == "undefined"
        assert (classify_topology(inv_raw).values == 0).all()  # sector_boundary


# -- NaN ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("component", [0, 1])
def test_nan_velocity_stays_in_its_neighbourhood(component):
    """NaN at one particle: NaN and flagged at it and within its support, nowhere else;
    smoothing does not spread it (component 1 leaves A[0, 0] finite: every component is
    checked)."""
    x = lattice(2, jitter=0.2, seed=3)
    v = smooth_field(x)
    ref = velocity_gradient(dataset(x, v)).values
    bad = 210
    v[bad, component] = np.nan
    ds = dataset(x, v)
    A = velocity_gradient(ds)
    h = ds.attrs["smoothing_length"]
    near = np.linalg.norm(x - x[bad], axis=1) < 2 * h
    nan = np.isnan(A.values).any(axis=(1, 2))
    np.testing.assert_array_equal(nan, near)
    np.testing.assert_array_equal(A.vgt_valid.values, ~near)
    # Outside the support nothing changed, bit for bit.
    np.testing.assert_array_equal(A.values[~near], ref[~near])
    S = smooth_vgt(A, ds, eps_A=0.5, iterations=5)
    np.testing.assert_array_equal(np.isnan(S.values).any(axis=(1, 2)), near)
    assert np.isfinite(S.values[~near]).all()
    N = normalise_vgt(S)
    assert not N.vgt_normalised.values[near].any()
    assert (classify_flow(invariants(N)).values[near] == UNDEFINED).all()


def test_nan_tensor_component_is_not_smoothed_into_neighbours():
    x = lattice(2, jitter=0.2, seed=4)
    ds = dataset(x, smooth_field(x))
    A = velocity_gradient(ds)
    A[77, 1, 1] = np.nan  # only one component, not [0, 0]
    S = smooth_vgt(A, ds, eps_A=0.5, iterations=4)
    nan = np.isnan(S.values).any(axis=(1, 2))
    assert nan[77] and nan.sum() == 1


# -- eps_A: zero, negative, the stable limit ------------------------------------------------------


def test_eps_zero_is_no_smoothing():
    x = lattice(3, jitter=0.2, seed=5)
    v = smooth_field(x)
    v[17] = np.nan
    ds = dataset(x, v)
    A = velocity_gradient(ds)
    for iterations in (1, 4):
        S = smooth_vgt(A, ds, eps_A=0.0, iterations=iterations)
        np.testing.assert_array_equal(S.values, A.values)  # bit for bit, NaN included
        np.testing.assert_array_equal(S.vgt_valid.values, A.vgt_valid.values)


@pytest.mark.parametrize("eps", [-0.1, -1e-12, np.nan, np.inf])
def test_bad_eps_refused(eps):
    x = lattice(2)
    ds = dataset(x, x @ G2.T)
    A = velocity_gradient(ds)
    with pytest.raises(ValueError, match="eps_A"):
        smooth_vgt(A, ds, eps_A=eps)


def lattice_weights(dim, dx=DX):
    """Offsets and ``V W`` of a full lattice neighbourhood (self included, at index of r=0)."""
    k = KernelConstants("wendland_c2", smoothing_length(dx, NEIGHBOURS[dim], dim), dim)
    m = int(np.ceil(k.support / dx)) + 1
    off = lattice(dim, 2 * m + 1, dx=dx) - (m + 0.5) * dx
    r = np.linalg.norm(off, axis=1)
    return off, dx**dim * k.value(r) * (r < k.support), r


@pytest.mark.parametrize("dim", [2, 3])
def test_stable_limit_on_the_lattice(dim):
    off, w, r = lattice_weights(dim)
    D = w[r > 0].sum()
    # Fourier factor 1 - eps S(k); the highest mode over a k grid is the checkerboard.
    ks = np.linspace(0.0, np.pi / DX, 21 if dim == 2 else 11)
    K = np.stack([g.ravel() for g in np.meshgrid(*([ks] * dim), indexing="ij")], axis=1)
    S = (w * (1.0 - np.cos(K @ off.T))).sum(axis=1)
    assert np.allclose(K[S.argmax()], np.pi / DX)
    limit = 2.0 / S.max()
    assert 1.0 / D < limit < 2.0 / D  # the bounds of smooth_vgt's docstring
    np.testing.assert_allclose(limit, {2: 2.054, 3: 2.025}[dim], atol=1e-3)
    np.testing.assert_allclose(LATTICE_STABLE_EPS_A[dim], limit, atol=0.01)
    # Iterate a checkerboard (plus white noise in another component) 50 times.
    x = lattice(dim)
    ds = dataset(x, np.zeros_like(x), periodic=True)
    a = np.zeros((len(x), dim, dim))
    a[:, 0, 0] = (-1.0) ** np.round(x / DX - 0.5).sum(axis=1)
    a[:, 1, 0] = np.random.default_rng(6).normal(size=len(x))
    A = tensor(a)
    growth = {}
    for factor in (0.98, 1.02, 1.1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # above 1/D: warned, tested below
            out = smooth_vgt(A, ds, eps_A=factor * limit, iterations=50).values
        growth[factor] = (np.abs(out[:, 0, 0]).max(),  # the checkerboard had amplitude 1
                          np.abs(out[:, 1, 0]).max() / np.abs(a[:, 1, 0]).max())
    # The checkerboard: |1 - eps S|^50 = 0.36 / 6.9 (2D), 0.37 / 6.5 (3D).
    assert growth[0.98][0] < 0.5 and growth[1.02][0] > 3.0
    # White noise holds the checkerboard only with amplitude ~ N^-1/2, so it needs a
    # little more to show the blow-up (measured 0.64 at 1.02 x limit, 2D).
    assert growth[0.98][1] < 1.0 and growth[1.1][1] > 3.0


def test_limit_bounds_on_disordered_particles():
    """On a disordered set the true limit 2/lambda_max (dense eigenvalues) lies between the
    two kernel-sum bounds 1/max D and 2/max D of smooth_vgt's docstring, and the warning
    names the first."""
    dim, n = 2, SIDE[2]
    L = n * DX
    x = np.random.default_rng(7).uniform(0.0, L, (n * n, dim))
    ds = dataset(x, np.zeros_like(x), periodic=True)
    k = KernelConstants("wendland_c2", ds.attrs["smoothing_length"], dim)
    d = x[:, None, :] - x[None, :, :]
    d -= L * np.round(d / L)
    K = DX**dim * k.value(np.linalg.norm(d, axis=-1))
    np.fill_diagonal(K, 0.0)
    D = K.sum(axis=1)
    lam = np.linalg.eigvals(np.diag(D) - K).real.max()
    assert 1.0 / D.max() < 2.0 / lam < 2.0 / D.max()
    A = tensor(np.random.default_rng(8).normal(size=(len(x), dim, dim)))
    with pytest.warns(UserWarning) as record:
        smooth_vgt(A, ds, eps_A=1.01 / D.max())
    assert len(record) == 1
    assert f"eps_A={1.01 / D.max():g}" in str(record[0].message)
    assert f"{1.0 / D.max():.4g}" in str(record[0].message)
    # Beyond 2/lambda_max it really blows up.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        out = smooth_vgt(A, ds, eps_A=1.05 * 2.0 / lam, iterations=200).values
    assert np.abs(out).max() > 10 * np.abs(A.values).max()


def test_warning_once_per_call():
    x = lattice(2)
    frames = np.stack([x, x + 0.01])
    ds = dataset(frames, np.zeros_like(frames), periodic=True)
    A = velocity_gradient(ds)
    assert A.sizes["time"] == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 1.3 < 1/max D = 1.398: silent
        smooth_vgt(A, ds, eps_A=1.3, iterations=3)
    for eps, words in ((1.5, "somewhere in"), (3.0, "so repeated iterations blow up")):
        with pytest.warns(UserWarning) as record:
            smooth_vgt(A, ds, eps_A=eps, iterations=3)
        assert len(record) == 1, [str(r.message) for r in record]
        message = str(record[0].message)
        assert f"eps_A={eps:g}" in message and "1.398" in message and words in message
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # iterations = 0 smooths nothing: no warning
        smooth_vgt(A, ds, eps_A=3.0, iterations=0)


def test_warning_lazy():
    x = lattice(2)
    ds = dataset(np.stack([x, x]), np.zeros((2,) + x.shape), periodic=True).chunk({"time": 1})
    A = velocity_gradient(ds)
    S = smooth_vgt(A, ds, eps_A=1.5)  # lazy: nothing computed, nothing checked yet
    with pytest.warns(UserWarning, match="eps_A=1.5"):
        S.compute()


# -- scale and precision ---------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_scale_invariance(dim, scale):
    x = lattice(dim, n={2: 12, 3: 7}[dim], jitter=0.2, seed=9)
    v = smooth_field(x)
    ref = velocity_gradient(dataset(x, v))
    ref_s = smooth_vgt(ref, dataset(x, v), eps_A=0.5).values
    for s_v in (scale, 1.0):  # v scaled like x (A unchanged) or not (A scales by 1/s)
        ds = dataset(x * scale, v * s_v, dx=DX * scale)
        A = velocity_gradient(ds)
        factor = s_v / scale
        np.testing.assert_array_equal(A.vgt_valid.values, ref.vgt_valid.values)
        np.testing.assert_allclose(A.values, factor * ref.values, rtol=1e-9,
                                   atol=1e-12 * factor * np.abs(ref.values).max())
        S = smooth_vgt(A, ds, eps_A=0.5).values
        np.testing.assert_allclose(S, factor * ref_s, rtol=1e-9,
                                   atol=1e-12 * factor * np.abs(ref_s).max())


def test_float32_inputs_are_computed_in_float64():
    x = lattice(2, jitter=0.2, seed=10)
    v = smooth_field(x)
    ds32 = dataset(x.astype(np.float32), v.astype(np.float32))
    A32 = velocity_gradient(ds32)
    assert A32.dtype == np.float64
    A64 = velocity_gradient(dataset(x.astype(np.float32).astype(np.float64),
                                    v.astype(np.float32).astype(np.float64)))
    np.testing.assert_allclose(A32.values, A64.values, rtol=1e-5, atol=1e-6)


def near_degenerate(dim, n, rng):
    """Normalised tensors near the Delta = 0 surface: ``B J B^-1`` with ``J`` holding a
    double eigenvalue ``mu`` split by ``+-delta`` (real pair) or ``+-i delta`` (complex)."""
    B = rng.normal(size=(n, dim, dim))
    B = B[np.abs(np.linalg.det(B)) > 0.1]
    n = len(B)
    delta = 10.0 ** rng.uniform(-7, -1, n)
    J = np.zeros((n, dim, dim))
    J[:, -2, -2] = J[:, -1, -1] = rng.normal(size=n)
    J[:, -2, -1] = delta
    J[:, -1, -2] = rng.choice([-1.0, 1.0], n) * delta
    if dim == 3:
        J[:, 0, 0] = rng.normal(size=n)
    a = B @ J @ np.linalg.inv(B)
    return a / np.sqrt((a**2).sum(axis=(1, 2)))[:, None, None]


@pytest.mark.parametrize("dim", [2, 3])
def test_float32_classification_near_delta_zero(dim):
    rng = np.random.default_rng(11)
    A = tensor(near_degenerate(dim, 40000, rng))
    inv64, inv32 = invariants(A), invariants(A.astype(np.float32))
    assert inv32["Delta"].dtype == np.float32
    err = np.abs(inv32["Delta"].values - inv64["Delta"].values).max()
    threshold = {2: 1e-6, 3: 1e-8}[dim]
    assert err < 0.5 * threshold  # measured 3.4e-7 (2D), 3.6e-9 (3D)
    differ = classify_flow(inv64).values != classify_flow(inv32).values
    delta = np.abs(inv64["Delta"].values)
    # Never away from the surface; near it (this ensemble) 41% (2D) / 28% (3D).
    assert not differ[delta > threshold].any()
    assert 0.1 < differ.mean() < {2: 0.5, 3: 0.35}[dim]
    # Random normal 3D matrices are almost never that close: 0 of 400,000 measured.
    if dim == 3:
        B = tensor(rng.normal(size=(50000, 3, 3)))
        rate = np.mean(classify_flow(invariants(B)).values
                       != classify_flow(invariants(B.astype(np.float32))).values)
        assert rate < 1e-4


# -- the validity rule: the solver's, det M > 0.1 (tr M / d)^d (docs/method.md) ----------------


def test_validity_is_the_solvers_rule_on_the_moment_matrix():
    """A line of particles (collinear: det M = 0) and a short two-row strip (eigenvalue
    ratio of M 100, beyond 38) are refused; the full lattice's particles, free-surface rows
    and corners included, are all corrected, and exact for a linear field. The moment
    matrix is read back from the VGT of v = x (eq. 27 of x is M itself)."""
    from solver.core.operators import MOMENT_SHAPE_MIN

    x = lattice(2)
    strip = np.stack([np.array([0.0, 1.0, 0.0, 1.0]) * DX + 5.0,
                      np.array([0.0, 0.0, 0.1, 0.1]) * DX + 5.0], axis=1)
    line = np.stack([np.arange(6) * DX + 10.0, np.full(6, 10.0)], axis=1)
    x_all = np.vstack([x, strip, line])
    ds = dataset(x_all, x_all @ G2.T)
    A = velocity_gradient(ds)
    valid = A.vgt_valid.values
    n = len(x)
    assert valid[:n].all() and not valid[n:].any()
    np.testing.assert_allclose(A.values[:n], np.broadcast_to(G2, (n, 2, 2)), atol=1e-12)
    M = velocity_gradient(dataset(x_all, x_all.copy()), method="sph").values
    shape = np.linalg.det(M) / (np.trace(M, axis1=1, axis2=2) / 2) ** 2
    np.testing.assert_array_equal(valid, shape > MOMENT_SHAPE_MIN)


def test_deprecated_limits_warn_and_apply_on_top():
    """``max_condition`` / ``min_determinant`` still work: a DeprecationWarning, the same
    result where they are looser than the rule, fewer valid particles where stricter."""
    x = lattice(2, jitter=0.2, seed=4)
    ds = dataset(x, x @ G2.T)
    reference = velocity_gradient(ds)
    with pytest.warns(DeprecationWarning, match="max_condition"):
        loose = velocity_gradient(ds, max_condition=1e6, min_determinant=1e-6)
    np.testing.assert_array_equal(loose.values, reference.values)
    np.testing.assert_array_equal(loose.vgt_valid.values, reference.vgt_valid.values)
    with pytest.warns(DeprecationWarning):
        strict = velocity_gradient(ds, min_determinant=0.5)
    assert strict.vgt_valid.values.sum() < reference.vgt_valid.values.sum()
    assert (strict.vgt_valid.values <= reference.vgt_valid.values).all()
