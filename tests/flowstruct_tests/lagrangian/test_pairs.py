"""Pairs, relative dispersion (eq. 30), pair FTLE (eq. 31) and group invariant time series
(flowstruct.lagrangian) on synthetic trajectories with known answers, and the figures."""

import io
import math

import matplotlib
import numpy as np
import pytest

import flowstruct
from flowstruct import lagrangian as L
from flowstruct.plot import lagrangian as PL

matplotlib.use("Agg")


def _history(positions, times, *, kind=None, parent=None, particle=None, **attrs):
    positions = np.asarray(positions, dtype=np.float64)
    density = np.where(np.isfinite(positions[..., 0]), 1000.0, np.nan)
    return flowstruct.from_arrays(positions, np.zeros_like(positions), 1.0, density, 0.1,
                                  time=np.asarray(times, dtype=float), kind=kind,
                                  parent=parent, particle=particle, **attrs)


def _linear_map(x0, gradient_map, times):
    """Positions x(t) = M(t) x0 for each time."""
    return np.stack([x0 @ gradient_map(t).T for t in times])


def _strain(s):
    return lambda t: np.diag([math.exp(s * t), math.exp(-s * t)])


# -- pairs ---------------------------------------------------------------------------------------


def test_pairing_rule_on_a_known_configuration():
    # Points on a line: 0 -- 1 close, 2 -- 3 close; 4 alone beyond the radius.
    x = np.array([[0.0, 0], [0.1, 0], [1.0, 0], [1.25, 0], [5.0, 0]])
    ds = _history(x[None], [0.0])
    pairs = L.make_pairs(ds, radius=1.0)
    assert pairs.first.values.tolist() == [0, 2]
    assert pairs.second.values.tolist() == [1, 3]
    np.testing.assert_allclose(pairs.initial_separation.values, [0.1, 0.25])
    assert set(pairs.couple.values) == {"fluid-fluid"}
    # Without a radius, 4 pairs with nobody: everyone nearer is taken; N = 5 gives 2 couples.
    assert L.make_pairs(ds).sizes["pair"] == 2


def test_pairing_tie_goes_to_the_smaller_id():
    # 1 is equidistant from 0 and 2; 0 comes first and takes 1; 2 then pairs with 3.
    x = np.array([[1.0, 0], [0.0, 0], [2.0, 0], [3.5, 0]])
    ds = _history(x[None], [0.0], particle=[10, 11, 12, 13])
    pairs = L.make_pairs(ds)
    # ids ascending: 10 at x=1 has 11 (x=0) and 12 (x=2) at distance 1: takes 11.
    assert list(zip(pairs.first.values, pairs.second.values)) == [(10, 11), (12, 13)]


def test_pairs_do_not_depend_on_storage_order():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, size=(200, 2))
    ids = np.arange(200) * 3 + 7
    ds = _history(x[None], [0.0], particle=ids)
    perm = rng.permutation(200)
    shuffled = _history(x[perm][None], [0.0], particle=ids[perm])
    a, b = L.make_pairs(ds), L.make_pairs(shuffled)
    assert a.sizes["pair"] == 100
    np.testing.assert_array_equal(a.first.values, b.first.values)
    np.testing.assert_array_equal(a.second.values, b.second.values)
    # Every particle in exactly one couple.
    members = np.concatenate([a.first.values, a.second.values])
    assert np.unique(members).size == 200


def test_pairs_by_kind_and_parent_child():
    rng = np.random.default_rng(1)
    fluid = rng.uniform(0, 1, size=(20, 2))
    tracers = fluid[:6] + 1e-3
    x = np.vstack([fluid, tracers])
    kind = np.r_[np.zeros(20), np.full(6, 2)].astype(np.int8)
    parent = np.r_[np.full(20, -1), np.arange(6)]
    ds = _history(x[None], [0.0], kind=kind, parent=parent)
    tt = L.make_pairs(ds, np.arange(20, 26))
    assert set(tt.couple.values) == {"tracer-tracer"} and tt.sizes["pair"] == 3
    pc = L.make_pairs(ds, couple="parent")
    assert pc.first.values.tolist() == list(range(6))
    assert pc.second.values.tolist() == list(range(20, 26))
    np.testing.assert_allclose(pc.initial_separation.values, math.sqrt(2) * 1e-3)
    with pytest.raises(ValueError, match="parent"):
        L.make_pairs(_history(x[None], [0.0]), couple="parent")
    with pytest.raises(ValueError, match="not in the Dataset"):
        L.make_pairs(ds, [0, 999])


def test_particles_born_later_are_paired_when_they_exist():
    x = np.array([[[0.0, 0], [np.nan, np.nan]], [[0.0, 0], [0.2, 0]], [[0.0, 0], [0.4, 0]]])
    ds = _history(x, [0.0, 1.0, 2.0])
    pairs = L.make_pairs(ds)
    assert pairs.attrs["time"] == 1.0
    sep = L.pair_separation(ds, pairs)
    assert np.isnan(sep.values[0, 0])  # before pairing: not data
    np.testing.assert_allclose(sep.values[1:, 0], [0.2, 0.4])
    np.testing.assert_allclose(sep["elapsed"].values, [-1.0, 0.0, 1.0])


# -- dispersion and pair FTLE on known flows -------------------------------------------------------


def test_relative_dispersion_in_a_linear_strain_is_analytic():
    s = 0.5
    times = np.linspace(0.0, 3.0, 13)
    rng = np.random.default_rng(2)
    x0 = rng.uniform(-1, 1, size=(400, 2))
    ds = _history(_linear_map(x0, _strain(s), times), times)
    pairs = L.make_pairs(ds)
    f, g = pairs.first.values, pairs.second.values
    dx, dy = (x0[g] - x0[f]).T
    # Eq. 30: D^2(t) = mean over couples of dx^2 e^{2st} + dy^2 e^{-2st}.
    expected = np.sqrt([np.mean(dx ** 2 * math.exp(2 * s * t) + dy ** 2 * math.exp(-2 * s * t))
                        for t in times])
    D = L.relative_dispersion(ds, pairs)
    np.testing.assert_allclose(D.values, expected, rtol=1e-12)
    assert D.attrs["units"] == "m" and (D["pairs_counted"] == 200).all()
    D2 = L.relative_dispersion(ds, pairs, squared=True)
    np.testing.assert_allclose(D2.values, expected ** 2, rtol=1e-12)
    # Late-time growth rate of D is the strain rate: d ln D / dt = s (1 - 2 (B/A) e^{-4st})
    # to first order, with A = <dx^2>, B = <dy^2> (B/A ~ 1 here): 1.6% low on the last
    # interval (from t = 2.75); measured 1.4%. Tolerance 2%.
    rate = np.diff(np.log(D.values))[-1] / (times[1] - times[0])
    assert abs(rate - s) < 0.02 * s


def test_pair_ftle_known_answers():
    times = np.linspace(0.0, 2.0, 9)
    # Couples along x in a strain: eq. 31 gives the strain rate exactly.
    s = 0.8
    x0 = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 1.0], [0.05, 1.0]])
    ds = _history(_linear_map(x0, _strain(s), times), times)
    lam = L.pair_ftle(ds, L.make_pairs(ds))
    assert np.isnan(lam.values[0]).all()  # t - t0 = 0
    np.testing.assert_allclose(lam.values[1:], s, rtol=1e-12)
    # Solid rotation: zero.
    w = 1.3
    rotation = lambda t: np.array([[math.cos(w * t), -math.sin(w * t)],
                                   [math.sin(w * t), math.cos(w * t)]])
    ds = _history(_linear_map(x0, rotation, times), times)
    np.testing.assert_allclose(L.pair_ftle(ds, L.make_pairs(ds)).values[1:], 0.0, atol=1e-12)
    # Simple shear on a couple along y: d(t) = d0 sqrt(1 + (gamma t)^2).
    gamma = 0.7
    shear = lambda t: np.array([[1.0, gamma * t], [0.0, 1.0]])
    x0 = np.array([[0.0, 0.0], [0.0, 0.1]])
    ds = _history(_linear_map(x0, shear, times), times)
    lam = L.pair_ftle(ds, L.make_pairs(ds)).values[1:, 0]
    expected = 0.5 * np.log1p((gamma * times[1:]) ** 2) / times[1:]
    np.testing.assert_allclose(lam, expected, rtol=1e-12)


def test_parent_child_born_together_measure_from_first_separation():
    # The tracer starts exactly on its parent (d0 = 0) and drifts: eq. 31 is undefined at
    # the pairing frame, so the couple's reference is the first frame with d > 0.
    times = np.array([0.0, 1.0, 2.0, 3.0])
    parent = np.array([[0.0, 0.0]] * 4)
    child = np.array([[0.0, 0.0], [1e-4, 0.0], [2e-4, 0.0], [4e-4, 0.0]])
    x = np.stack([parent, child], axis=1)
    ds = _history(x, times, kind=np.array([0, 2], np.int8), parent=np.array([-1, 0]))
    pairs = L.make_pairs(ds, couple="parent")
    assert pairs.initial_separation.values[0] == 0.0
    lam = L.pair_ftle(ds, pairs)
    assert lam["reference_time"].values[0] == 1.0
    np.testing.assert_allclose(lam.values[:, 0], [np.nan, np.nan, math.log(2), math.log(4) / 2])
    D = L.relative_dispersion(ds, pairs)
    np.testing.assert_allclose(D.values, [0.0, 1e-4, 2e-4, 4e-4])


def test_periodic_separation_uses_the_minimum_image():
    x = np.array([[[0.05, 0.5], [0.95, 0.5]], [[0.1, 0.5], [0.9, 0.5]]])
    ds = _history(x, [0.0, 1.0], periodic=np.array([1, 0]), domain_lower=np.array([0.0, 0.0]),
                  domain_upper=np.array([1.0, 1.0]))
    pairs = L.make_pairs(ds)
    np.testing.assert_allclose(pairs.initial_separation.values, [0.1])
    np.testing.assert_allclose(L.pair_separation(ds, pairs).values[:, 0], [0.1, 0.2])


# -- invariants of a marked group --------------------------------------------------------------------


def _linear_velocity_history(G, n_frames=3):
    """A lattice of fluid particles moving with v = G x (frozen positions: the VGT is a
    per-frame quantity) and tracers scattered inside."""
    dx = 0.05
    g = (np.arange(20) + 0.5) * dx
    gx, gy = np.meshgrid(g, g)
    fluid = np.column_stack([gx.ravel(), gy.ravel()])
    rng = np.random.default_rng(3)
    tracers = rng.uniform(0.35, 0.65, size=(12, 2))
    x = np.vstack([fluid, tracers])
    kind = np.r_[np.zeros(len(fluid)), np.full(12, 2)].astype(np.int8)
    times = np.arange(n_frames) * 0.1
    pos = np.stack([x] * n_frames)
    vel = pos @ np.asarray(G).T
    rho = np.where(kind == 0, 1000.0, np.nan)[None].repeat(n_frames, 0)
    h = 1.2 * dx
    ds = flowstruct.from_arrays(pos, vel, 1000.0 * dx ** 2, rho, h, time=times, kind=kind)
    centre = np.flatnonzero((kind == 0) & (np.abs(x - 0.5).max(axis=1) < 0.15))
    return ds, centre, np.arange(len(fluid), len(x))


def test_group_invariants_of_a_linear_field():
    G = np.array([[0.3, -1.0], [0.6, -0.1]])
    ds, fluid_ids, tracer_ids = _linear_velocity_history(G)
    P, Q = -np.trace(G), np.linalg.det(G)  # 2D: P = -tr A, Q = det A
    for ids in (fluid_ids, tracer_ids):
        inv = L.group_invariants(ds, ids)
        # The corrected VGT (and CSPM at points) is exact for a linear field: round-off.
        np.testing.assert_allclose(inv["P"].values, P, atol=1e-10)
        np.testing.assert_allclose(inv["Q"].values, Q, atol=1e-10)
        np.testing.assert_allclose(inv["Q_std"].values, 0.0, atol=1e-10)
        assert (inv["count"].values == len(ids)).all()
    both = L.group_vgt(ds, np.r_[fluid_ids, tracer_ids])
    assert both.sizes["particle"] == len(fluid_ids) + len(tracer_ids)
    normalised = L.group_invariants(ds, tracer_ids, normalise=True)
    np.testing.assert_allclose(normalised["Q"].values, Q / (G ** 2).sum(), atol=1e-10)
    with pytest.raises(ValueError, match="neither fluid nor tracer"):
        L.group_vgt(flowstruct.from_arrays(np.zeros((2, 2)), np.zeros((2, 2)), 1.0,
                                           np.ones(2), 0.1, kind=[0, 1]), [1])


# -- figures ---------------------------------------------------------------------------------------


def test_figures_are_returned():
    import matplotlib.figure

    s = 0.5
    times = np.linspace(0.0, 2.0, 5)
    rng = np.random.default_rng(4)
    x0 = rng.uniform(-1, 1, size=(40, 2))
    ds = _history(_linear_map(x0, _strain(s), times), times)
    pairs = L.make_pairs(ds)
    D = L.relative_dispersion(ds, pairs)
    lam = L.pair_ftle(ds, pairs)
    figs = [
        PL.plot_trajectories(ds, {"SPH": pairs.first.values, "passive": pairs.second.values}),
        PL.plot_trajectories(ds, pairs.first.values, side_by_side=False),
        PL.plot_dispersion({"SPH": D, "mixed": D * 0.01}, {"SPH": lam, "mixed": lam}),
        PL.plot_ftle_field(flowstruct.lagrangian.ftle.ftle_field(ds, 0.0, 2.0), ds=ds),
        PL.plot_ftle_field(np.arange(6.0), np.column_stack([np.arange(6.0) % 3,
                                                            np.arange(6) // 3]), shape=(2, 3)),
    ]
    G = np.array([[0.3, -1.0], [0.6, -0.1]])
    ds2, fluid_ids, tracer_ids = _linear_velocity_history(G)
    figs.append(PL.plot_group_invariants({"SPH": L.group_invariants(ds2, fluid_ids),
                                          "passive": L.group_invariants(ds2, tracer_ids)}))
    for fig in figs:
        assert isinstance(fig, matplotlib.figure.Figure)
        fig.savefig(io.BytesIO(), format="png")  # draws: layout errors surface here
    assert len(figs[2].axes) == 2 and figs[2].axes[0].get_yscale() == "log"
    assert len(figs[-1].axes) == 2  # 2D: P and Q


def test_dask_backed_histories_give_the_same_answers():
    G = np.array([[0.3, -1.0], [0.6, -0.1]])
    ds, fluid_ids, tracer_ids = _linear_velocity_history(G)
    lazy = ds.chunk({"time": 1})
    for ids in (fluid_ids, tracer_ids):
        eager = L.group_invariants(ds, ids)
        lazy_inv = L.group_invariants(lazy, ids).compute()
        np.testing.assert_allclose(lazy_inv["Q"].values, eager["Q"].values, rtol=1e-12)
    times = np.linspace(0.0, 1.0, 3)
    x0 = np.random.default_rng(5).uniform(-1, 1, size=(30, 2))
    ds = _history(_linear_map(x0, _strain(0.5), times), times)
    pairs = L.make_pairs(ds.chunk({"time": 1}))
    np.testing.assert_allclose(L.relative_dispersion(ds.chunk({"time": 1}), pairs).values,
                               L.relative_dispersion(ds, L.make_pairs(ds)).values)
    # 30 scattered points are sparser than the default radius (2 h = 0.2): lift it.
    field = flowstruct.lagrangian.ftle.ftle_field(ds.chunk({"time": 1}), 0.0, 1.0, radius=10.0)
    np.testing.assert_allclose(field.values, 0.5, atol=1e-12)
