"""FTLE fields and advection (flowstruct.lagrangian.ftle) against known answers.

Synthetic flow maps with exact FTLEs (linear strain, solid rotation, simple shear), RK4
advection against exact solutions, degenerate neighbourhoods, periodic wrapping, the FTLE
field of a particle history, and the double gyre of Shadden, Lekien & Marsden (2005)
against a grid central-difference FTLE computed independently here.
"""

import math

import numpy as np
import pytest

import flowstruct
from flowstruct.lagrangian import ftle as F


def _scattered(n, d, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(n, d))


# -- synthetic flow maps with exact answers --------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_linear_strain_ftle_is_the_strain_rate(d):
    s, T = 0.7, 2.5
    stretch = np.ones(d)
    stretch[0], stretch[-1] = math.exp(s * T), math.exp(-s * T)
    x0 = _scattered(2000, d)
    ftle, valid, count = F.ftle_from_flow_map(x0, x0 * stretch, T)
    assert valid.all()
    assert (count == 3 ** d - 1).all()
    # The least-squares gradient is exact for an affine map: only round-off remains.
    np.testing.assert_allclose(ftle, s, rtol=0, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
def test_solid_rotation_ftle_is_zero(d):
    theta, T = 1.1, 3.0
    c, s = math.cos(theta), math.sin(theta)
    rot = np.eye(d)
    rot[:2, :2] = [[c, -s], [s, c]]
    x0 = _scattered(1500, d, seed=1)
    ftle, valid, _ = F.ftle_from_flow_map(x0, x0 @ rot.T + 3.0, T)  # rotation + translation
    assert valid.all()
    np.testing.assert_allclose(ftle, 0.0, atol=1e-12)


def test_simple_shear_ftle_matches_the_cauchy_green_tensor():
    gamma, T = 0.8, 2.0
    g = gamma * T
    x0 = _scattered(1500, 2, seed=2)
    x1 = x0.copy()
    x1[:, 0] += g * x0[:, 1]
    # C = F^T F with F = [[1, g], [0, 1]]: C = [[1, g], [g, 1 + g^2]].
    lam = 1.0 + 0.5 * g * g + g * math.sqrt(1.0 + 0.25 * g * g)
    expected = 0.5 * math.log(lam) / T
    ftle, valid, _ = F.ftle_from_flow_map(x0, x1, T)
    assert valid.all()
    np.testing.assert_allclose(ftle, expected, rtol=1e-12)


def test_backward_ftle_uses_absolute_time():
    s, T = 0.5, 2.0
    x0 = _scattered(500, 2, seed=3)
    x_later = x0 * [math.exp(s * T), math.exp(-s * T)]
    # Backward map: from the later positions back to the earlier ones, T = -2.
    ftle, valid, _ = F.ftle_from_flow_map(x_later, x0, -T)
    assert valid.all()
    np.testing.assert_allclose(ftle, s, atol=1e-12)


def test_degenerate_neighbourhoods_are_flagged():
    # Collinear points in 2D: M is singular, F undetermined -> NaN and invalid everywhere.
    x0 = np.column_stack([np.linspace(0, 1, 50), np.zeros(50)])
    ftle, valid, _ = F.ftle_from_flow_map(x0, 2.0 * x0, 1.0)
    assert not valid.any() and np.isnan(ftle).all()
    # Coplanar points in 3D: same.
    x0 = np.column_stack([_scattered(200, 2, seed=4), np.zeros(200)])
    ftle, valid, _ = F.ftle_from_flow_map(x0, x0, 1.0)
    assert not valid.any()
    # An isolated point beyond the radius, and a point absent (NaN) from the end frame.
    x0 = np.vstack([_scattered(300, 2, seed=5) * 0.5, [[10.0, 10.0]]])
    x1 = x0.copy()
    x1[7] = np.nan
    ftle, valid, count = F.ftle_from_flow_map(x0, x1, 1.0, radius=0.3)
    assert not valid[-1] and count[-1] == 0
    assert not valid[7] and np.isnan(ftle[7])
    # Nobody else uses the NaN point: the others see an identity map and are valid.
    others = np.ones(len(x0), bool)
    others[[7, len(x0) - 1]] = False
    assert valid[others].all()
    np.testing.assert_allclose(ftle[others], 0.0, atol=1e-12)


def test_periodic_wrap_is_not_stretching():
    # A translation across a periodic seam: without the period the seam looks like an
    # enormous stretch; with it the map is a translation (FTLE 0).
    rng = np.random.default_rng(6)
    x0 = rng.uniform(0.0, 1.0, size=(2000, 2))
    x1 = np.mod(x0 + [0.37, 0.0], 1.0)
    ftle, valid, _ = F.ftle_from_flow_map(x0, x1, 1.0, period=[1.0, 0.0])
    assert valid.all()
    np.testing.assert_allclose(ftle, 0.0, atol=1e-10)
    naive, _, _ = F.ftle_from_flow_map(x0, x1, 1.0)
    assert np.nanmax(naive) > 1.0


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="x1 must have the shape"):
        F.ftle_from_flow_map(np.zeros((5, 2)), np.zeros((4, 2)), 1.0)
    with pytest.raises(ValueError, match="non-zero"):
        F.ftle_from_flow_map(np.zeros((5, 2)), np.zeros((5, 2)), 0.0)
    with pytest.raises(ValueError, match="rk4"):
        F.advect(F.double_gyre(), np.zeros((1, 2)), 0, 1, method="euler")


# -- advection ---------------------------------------------------------------------------------


def test_rk4_advection_of_a_linear_strain_matches_the_exponential():
    s, T = 0.6, 3.0
    x0 = _scattered(100, 2, seed=7)
    x1 = F.advect(F.linear_flow([[s, 0.0], [0.0, -s]]), x0, 0.0, T, dt=0.05)
    exact = x0 * [math.exp(s * T), math.exp(-s * T)]
    # RK4's one-step factor misses exp(z), z = s dt = 0.03, by z^5 / 120 = 2e-10: over the
    # 60 steps a relative error of 1.2e-8 (measured 1.25e-8 on the stretched component).
    np.testing.assert_allclose(x1, exact, rtol=2e-8)
    ftle, _, _ = F.ftle_from_flow_map(x0, x1, T)
    np.testing.assert_allclose(ftle, s, atol=1e-8)


def test_the_three_callable_kinds_agree():
    flow = F.double_gyre()
    x0 = np.array([[0.3, 0.4], [1.2, 0.7], [1.9, 0.1]])
    compiled = F.advect(flow, x0, 0.0, 2.0, steps=40)
    vectorised = F.advect(lambda x, t: flow(x, t), x0, 0.0, 2.0, steps=40)
    np.testing.assert_allclose(vectorised, compiled, rtol=0, atol=1e-14)
    # A solid rotation written as a numba point function: exact circle.
    import numba

    @numba.njit
    def rotation(x, t, out):
        out[0] = -x[1]
        out[1] = x[0]

    x1 = F.advect(rotation, np.array([[1.0, 0.0]]), 0.0, math.pi / 2, steps=200)
    np.testing.assert_allclose(x1, [[0.0, 1.0]], atol=1e-9)


# -- FTLE field of a particle history --------------------------------------------------------


def _strain_history(s=0.4, times=(0.0, 1.0, 2.0)):
    rng = np.random.default_rng(8)
    g = np.arange(12) * 0.1
    gx, gy = np.meshgrid(g, g)
    x0 = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.02, 0.02, (144, 2))
    pos = np.stack([x0 * [math.exp(s * t), math.exp(-s * t)] for t in times])
    kind = np.zeros(144, np.int8)
    kind[:5] = 1  # walls: not part of the flow map
    pos[2, 10] = np.nan  # a particle absent from the last frame
    ds = flowstruct.from_arrays(pos, np.zeros_like(pos), 1.0, np.ones(pos.shape[:2]), 0.15,
                                time=np.asarray(times), kind=kind)
    return ds, s


def test_ftle_field_of_a_history_forward_and_backward():
    ds, s = _strain_history()
    fwd = F.ftle_field(ds, 0.0, 2.0)
    assert fwd.attrs["direction"] == "forward" and fwd.attrs["T"] == 2.0
    assert fwd.attrs["units"] == "s-1"
    assert np.isnan(fwd.values[:5]).all() and not fwd["ftle_valid"].values[:5].any()
    assert np.isnan(fwd.values[10])
    keep = fwd["ftle_valid"].values
    assert keep.sum() == 144 - 6
    np.testing.assert_allclose(fwd.values[keep], s, atol=1e-12)
    bwd = F.ftle_field(ds, 2.0, 0.9)  # nearest frames: t = 2 back to t = 1
    assert bwd.attrs["direction"] == "backward" and bwd.attrs["T"] == -1.0
    np.testing.assert_allclose(bwd.values[bwd["ftle_valid"].values], s, atol=1e-12)
    with pytest.raises(ValueError, match="same frame"):
        F.ftle_field(ds, 0.0, 0.1)


# -- the double gyre ---------------------------------------------------------------------------

NX, NY = 401, 201
X = np.linspace(0.0, 2.0, NX)
Y = np.linspace(0.0, 1.0, NY)


@pytest.fixture(scope="module")
def gyre_maps():
    gx, gy = np.meshgrid(X, Y)  # [j, i]: x fastest
    seeds = np.column_stack([gx.ravel(), gy.ravel()])
    flow = F.double_gyre(A=0.1, epsilon=0.25, omega=2 * math.pi / 10)
    return seeds, {T: F.advect(flow, seeds, 0.0, T, dt=0.05) for T in (10.0, -10.0)}


def _central_difference_ftle(x1, T):
    """Independent grid FTLE: central differences of the flow map on the 401 x 201 grid."""
    phi = x1.reshape(NY, NX, 2)
    dx, dy = X[1] - X[0], Y[1] - Y[0]
    f = np.empty((NY - 2, NX - 2, 2, 2))
    f[..., :, 0] = (phi[1:-1, 2:] - phi[1:-1, :-2]) / (2 * dx)
    f[..., :, 1] = (phi[2:, 1:-1] - phi[:-2, 1:-1]) / (2 * dy)
    c = np.einsum("...ki,...kj->...ij", f, f)
    tr, det = c[..., 0, 0] + c[..., 1, 1], np.linalg.det(c)
    lam = 0.5 * tr + np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))
    return 0.5 * np.log(lam) / abs(T)  # interior points only, (NY - 2, NX - 2)


def test_double_gyre_step_is_converged():
    # The documented step (dt = 0.05, 200 steps over |T| = 10) against a half step, on a
    # sample of 2000 seeds: the positions agree to 4e-5 at worst (seeds on ridges, where
    # errors grow like exp(FTLE T) ~ 200) and 1e-7 in the median.
    rng = np.random.default_rng(9)
    seeds = np.column_stack([rng.uniform(0, 2, 2000), rng.uniform(0, 1, 2000)])
    flow = F.double_gyre()
    full = F.advect(flow, seeds, 0.0, 10.0, dt=0.05)
    half = F.advect(flow, seeds, 0.0, 10.0, dt=0.025)
    err = np.abs(full - half).max(axis=1)
    assert err.max() < 1e-4 and np.median(err) < 1e-6


@pytest.mark.parametrize("T", [10.0, -10.0])
def test_double_gyre_matches_grid_central_differences(gyre_maps, T):
    seeds, maps = gyre_maps
    grid = _central_difference_ftle(maps[T], T)
    interior = (slice(1, -1), slice(1, -1))
    # With the 2 d axis neighbours the least-squares fit *is* the central difference:
    # agreement to round-off (1e-10, FTLEs are ~0.5).
    axis4, valid4, _ = F.ftle_from_flow_map(seeds, maps[T], T, neighbours=4)
    assert valid4.all()
    np.testing.assert_allclose(axis4.reshape(NY, NX)[interior], grid, rtol=0, atol=1e-10)
    # The default full 3x3 stencil (8 neighbours) averages three differences: measured
    # median relative difference 3.6e-4, 90th percentile 2.1e-3, ridge peaks 4% lower
    # (0.538 vs 0.563). Tolerances: median 2e-3, 90th percentile 1e-2, peak 8%, and the
    # ridge sets (FTLE above 80% of the peak) overlapping by Jaccard index >= 0.7.
    full, valid, _ = F.ftle_from_flow_map(seeds, maps[T], T)
    assert valid.all()
    full = full.reshape(NY, NX)[interior]
    rel = np.abs(full - grid) / np.abs(grid).clip(1e-3)
    assert np.median(rel) < 2e-3
    assert np.percentile(rel, 90) < 1e-2
    assert abs(full.max() / grid.max() - 1) < 0.08
    ridge_grid, ridge_full = grid > 0.8 * grid.max(), full > 0.8 * full.max()
    jaccard = (ridge_grid & ridge_full).sum() / (ridge_grid | ridge_full).sum()
    assert jaccard >= 0.7, jaccard


def test_double_gyre_ridges_are_where_the_literature_puts_them(gyre_maps):
    seeds, maps = gyre_maps
    fwd = F.ftle_from_flow_map(seeds, maps[10.0], 10.0)[0].reshape(NY, NX)
    bwd = F.ftle_from_flow_map(seeds, maps[-10.0], -10.0)[0].reshape(NY, NX)
    # 1. Symmetry: the double gyre is invariant under (x, y, t) -> (2 - x, 1 - y, -t), so
    #    the backward field (attracting LCS) is the forward field (repelling LCS) turned by
    #    180 degrees about (1, 0.5), as the literature's figures show. Exact in the
    #    interior up to round-off amplified by the stretching (measured 3e-13); the walls'
    #    rows and columns are excluded (sin(pi * 1) is 1.2e-16, not 0: seeds on y = 1
    #    leave the wall, seeds on y = 0 do not).
    np.testing.assert_allclose(bwd[1:-1, 1:-1], fwd[::-1, ::-1][1:-1, 1:-1], atol=1e-9)
    # 2. Shadden et al. (2005): at t0 = 0 the repelling LCS (forward ridge) rises from the
    #    bottom wall next to the separatrix x = 1, displaced towards x > 1 (the hyperbolic
    #    trajectory on y = 0 oscillates inside the band swept by the instantaneous
    #    stagnation point, x in [3 - sqrt 5, (sqrt 5 - 1) / 0.5 - 1] = [0.764, 1.236]).
    #    Measured ridge crest: x = 1.11 at y = 0.05 and 0.1, 1.12 at 0.25, 1.155 at 0.5.
    inner = (X > 0.05) & (X < 1.95)  # the walls' own high values excluded
    for y, lo, hi in ((0.05, 1.0, 1.236), (0.1, 1.0, 1.236), (0.25, 1.0, 1.236)):
        j = round(y * (NY - 1))
        crest = X[inner][np.argmax(fwd[j, inner])]
        assert lo < crest < hi, (y, crest)
        # ... and the attracting LCS descends from the top wall at the mirrored place.
        jb = NY - 1 - j
        crest_b = X[inner][np.argmax(bwd[jb, inner])]
        assert 2 - hi < crest_b < 2 - lo, (1 - y, crest_b)
    # 3. The ridge's FTLE: ~0.53 s-1 along its length at T = 10 (0.50-0.54 measured), three
    #    times the median of the field (0.17) and far above the left gyre's coherent core,
    #    where the flow is nearly a rotation (minimum 0.0015 in [0.3, 0.8] x [0.55, 0.85]).
    assert 0.45 < fwd[20:101, 200:260].max() < 0.6
    assert np.median(fwd) < 0.5 * fwd[20:101, 200:260].max()
    assert fwd[110:171, 60:161].min() < 0.02


def test_nonlinear_map_on_jittered_3d_particles_converges():
    # x1 = x0 + eps sin(k y) e_x: F = I + gamma(y) e_x e_y^T with gamma = eps k cos(k y), a
    # local shear whose FTLE is known pointwise. Disordered (jittered 0.2 dx) 3D particles:
    # the least-squares gradient of a curved map carries an O(dx) error where the
    # neighbourhood is not symmetric. Measured RMS error (interior) 0.027 at 20^3 and
    # 0.013 at 40^3, median 0.017 -> 0.007, for FTLEs up to 0.8. Tolerances: the RMS at
    # least 1.8x smaller on halving dx (first order), median below 0.01 at 40^3.
    eps, k = 0.3, 2 * math.pi
    rms = {}
    for m in (20, 40):
        rng = np.random.default_rng(10)
        dx = 1.0 / m
        axis = (np.arange(m) + 0.5) * dx
        lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        x0 = lattice + rng.uniform(-0.2, 0.2, lattice.shape) * dx
        x1 = x0.copy()
        x1[:, 0] += eps * np.sin(k * x0[:, 1])
        gamma = eps * k * np.cos(k * x0[:, 1])
        lam = 1 + 0.5 * gamma ** 2 + np.abs(gamma) * np.sqrt(1 + 0.25 * gamma ** 2)
        exact = 0.5 * np.log(lam)
        ftle, valid, _ = F.ftle_from_flow_map(x0, x1, 1.0)
        assert valid.all()
        inner = np.all((x0 > 0.15) & (x0 < 0.85), axis=1)
        err = np.abs(ftle - exact)[inner]
        rms[m] = np.sqrt(np.mean(err ** 2))
        median = np.median(err)
    assert rms[20] / rms[40] > 1.8, rms
    assert median < 0.01


def test_analytic_flows_keep_their_import_paths():
    from flowstruct.lagrangian import analytic_flows

    for name in ("AnalyticFlow", "advect", "double_gyre", "linear_flow"):
        assert getattr(F, name) is getattr(analytic_flows, name)
    for name in ("advect", "double_gyre", "linear_flow"):
        assert getattr(flowstruct, name) is getattr(analytic_flows, name)


def test_user_period_must_have_one_entry_per_axis():
    x0 = np.random.default_rng(1).uniform(size=(50, 2))
    with pytest.raises(ValueError, match="period must have 2 entries"):
        F.ftle_from_flow_map(x0, x0, 1.0, period=[1.0, 1.0, 1.0])
