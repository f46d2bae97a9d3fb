"""The solver against known answers: hydrostatics, Martin & Moyce's dam break, Taylor-Green
decay, and exact conservation. Sizes are what CI affords; finer runs are marked slow.

Each tolerance is stated next to its assertion with the reason for its size.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import read_reference_csv

import solver
from flowstruct import open_history

G = 9.81


def _run(tmp_path, name, **overrides):
    scene = solver.load_scene(name, **overrides)
    out = tmp_path / f"{name}.nc"
    summary = solver.run(scene, out, progress=False, overwrite=True)  # a test may run twice
    assert summary.status == "completed"
    return scene, open_history(out), summary


# ---- still water ------------------------------------------------------------------------

@pytest.mark.parametrize("name,overrides", [
    ("still_water_2d", {"spacing": 0.025, "end_time": 1.0, "output_interval": 0.1}),
    # Under full gravity from a hydrostatic start (the scene ramps gravity instead).
    ("still_water_3d", {"spacing": 0.025, "end_time": 0.3, "output_interval": 0.05,
                        "numerics.gravity_ramp_time": 0.0, "block.0.pressure": "hydrostatic"}),
])
def test_still_water_stays_still_with_hydrostatic_pressure(tmp_path, name, overrides):
    scene, ds, _ = _run(tmp_path, name, **overrides)
    dim = scene.dimension
    fluid = ds.kind.values == 0
    up = dim - 1  # gravity along the last axis
    block = scene.blocks[0]
    depth = block.upper[up] - block.lower[up]
    x = ds.position.values[:, fluid]  # (time, particle, space)

    # No particle crosses a wall: the inner faces are the block's faces (open top).
    lo = np.asarray(scene.walls[0].lower)
    hi = np.asarray(scene.walls[0].upper)
    for k in range(dim):
        assert x[..., k].min() >= lo[k], f"a fluid particle crossed the wall at -{'xyz'[k]}"
        if k != up:
            assert x[..., k].max() <= hi[k], f"a fluid particle crossed the wall at +{'xyz'[k]}"

    # Pressure against depth at the last frame, away from the free surface (where the
    # kernel is truncated) and from the walls. A straight-line fit p = p0 - s z must have
    # s within 3% of rho0 g (the SPH gradient is exact on the lattice; what is left is the
    # settled, slightly disordered state) and p0 within 3% of rho0 g H; the scatter about
    # the line (WCSPH's acoustic pressure noise plus a static row-to-row zig-zag of a few
    # per cent) has an RMS under 4% of rho0 g H.
    h = scene.smoothing_length
    z = x[-1, :, up]
    p = ds.pressure.values[-1, fluid]
    interior = (z < depth - 2 * h) & (z > 2 * h)
    for k in range(dim):
        if k != up:
            interior &= (x[-1, :, k] > lo[k] + 2 * h) & (x[-1, :, k] < hi[k] - 2 * h)
    rho0 = scene.fluid.rho0
    scale = rho0 * G * depth
    slope, p0 = np.polyfit(z[interior], p[interior], 1)
    assert -slope == pytest.approx(rho0 * G, rel=0.03)
    assert p0 == pytest.approx(scale, rel=0.03)
    residual = p[interior] - (p0 + slope * z[interior])
    assert np.sqrt(np.mean(residual**2)) < 0.04 * scale

    # Kinetic energy decays towards zero: at the end the mean speed is under 1% of the
    # long-wave speed sqrt(g H), and smaller than in the first half of the run.
    v = np.linalg.norm(ds.velocity.values[:, fluid], axis=-1)
    mean_speed = v.mean(axis=1)
    assert mean_speed[-1] < 0.01 * math.sqrt(G * depth)
    assert mean_speed[-1] < mean_speed[1: len(mean_speed) // 2 + 1].max()


def _rest_measures(scene, ds):
    """A still-water history's frame times, its fastest fluid particle per frame in units
    of sqrt(g H), and each fluid particle's pressure error (p - rho0 g(t) (H - z)) /
    (rho0 g H) per frame, with z the height along gravity and g(t) the gravity acting
    (``g (1 - cos(pi t / t_r)) / 2`` while it ramps, numerics.gravity_ramp_time)."""
    up = scene.dimension - 1
    depth = scene.blocks[0].upper[up] - scene.blocks[0].lower[up]
    fluid = ds.kind.values == 0
    t = ds.time.values
    speed = np.linalg.norm(ds.velocity.values[:, fluid], axis=-1).max(axis=1)
    z = ds.position.values[:, fluid, up]
    rho0, ramp = scene.fluid.rho0, scene.numerics.gravity_ramp_time
    g = G * np.where(t < ramp, 0.5 * (1.0 - np.cos(np.pi * t / max(ramp, 1e-300))), 1.0)
    hydrostatic = rho0 * g[:, None] * (depth - z)
    error = (ds.pressure.values[:, fluid] - hydrostatic) / (rho0 * G * depth)
    return t, speed / math.sqrt(G * depth), error


@pytest.mark.parametrize("end_time", [2.0, pytest.param(10.0, marks=pytest.mark.slow)])
def test_still_water_2d_meets_the_rest_target(tmp_path, end_time):
    """The still-water target of docs/method.md §1, at the scene's own spacing and scheme
    ("delta", no pressure clamp): at every frame the fastest fluid particle moves at less
    than 1e-3 sqrt(g H), and every fluid particle's pressure is within 1% of rho0 g H of
    the hydrostatic rho0 g (H - y).

    Measured (output every 0.05 s over 10 s): max speed 6.9e-4 sqrt(g H) (t = 0.1 s),
    1.9e-4 from t = 0.5 s, 2e-5 at 10 s; pressure error at most 0.65%. With the pressure
    clamp the surface row's settling made a start-up peak of 3.2e-3 sqrt(g H). The paper's
    scheme fails both targets (8e-3 sqrt(g H) and 7% at 10 s)."""
    scene, ds, _ = _run(tmp_path, "still_water_2d", end_time=end_time, output_interval=0.05)
    assert scene.numerics.scheme == "delta" and not scene.fluid.clamp_negative_pressure
    t, speed, error = _rest_measures(scene, ds)
    assert speed.max() < 1e-3
    assert speed[t >= 0.5].max() < 3e-4
    assert speed[-1] < speed[t >= 0.5][0]  # still settling, not drifting
    assert np.abs(error).max() < 0.01


@pytest.mark.parametrize("end_time", [3.5, pytest.param(10.0, marks=pytest.mark.slow)])
def test_still_water_3d_stays_at_rest(tmp_path, end_time):
    """The 3D tank as bundled (delta scheme, 100 neighbours, no pressure clamp, gravity
    ramped over 3 s from water at rest, docs/method.md §1): at every frame, the ramp
    included, the fastest fluid particle moves at less than 1e-3 sqrt(g H) and every fluid
    particle's pressure is within 1% of rho0 g H of the hydrostatic pressure of the gravity
    acting.

    Measured (output every 0.05 s over 10 s): at most 7.4e-4 sqrt(g H) (t = 1.35 s, in the
    ramp, while the water takes its weight), 2.1e-4 after it, 1.3e-4 at 10 s; pressure
    error at most 0.57%. Started hydrostatic under full gravity (the test above) the
    water peaks at 2.2e-3 sqrt(g H) and 1.07% in the first 0.1 s. At the paper's 55
    neighbours a side-wall mode grows to 2.6e-2 by 1.5 s, which these bounds catch."""
    scene, ds, _ = _run(tmp_path, "still_water_3d", end_time=end_time, output_interval=0.05)
    assert scene.numerics.scheme == "delta" and scene.neighbours == 100
    assert scene.numerics.gravity_ramp_time == 3.0
    t, speed, error = _rest_measures(scene, ds)
    assert speed.max() < 1e-3
    assert speed[t >= 3.0].max() < 3e-4  # at rest once the weight is on
    assert np.abs(error).max() < 0.01


# ---- dam break --------------------------------------------------------------------------

def _surge_front(scene, ds):
    """Front position Z = x_front / a and time T = t sqrt(2 g / a) (M&M's n^2 = 2 scaling)."""
    a = scene.blocks[0].upper[0] - scene.blocks[0].lower[0]
    fluid = ds.kind.values == 0
    x = ds.position.values[:, fluid, 0]
    front = x.max(axis=1) + 0.5 * scene.spacing  # the particle stands for dx of fluid
    t = ds.time.values
    return t * math.sqrt(2 * G / a), front / a


def _residual_height(scene, ds, band=0.1):
    """Martin & Moyce's residual column height H = eta / (2a) at the back wall against
    their tau = t sqrt(g / a): eta is the highest fluid particle within ``band`` a of the
    wall (x = 0), plus dx/2 (benchmarks/dam_break_convergence.py measures it alike)."""
    a = scene.blocks[0].upper[0] - scene.blocks[0].lower[0]
    height = scene.blocks[0].upper[1] - scene.blocks[0].lower[1]
    fluid = ds.kind.values == 0
    x, y = ds.position.values[:, fluid, 0], ds.position.values[:, fluid, 1]
    top = np.where(x < band * a, y, -np.inf).max(axis=1) + 0.5 * scene.spacing
    return ds.time.values * math.sqrt(G / a), top / height


@pytest.fixture(scope="module")
def dam_break_a25(tmp_path_factory):
    """The bundled 2D dam break at a / dx = 25 to T = 3.4 (tau = 2.4), past Table 2's last
    point (T = 3.33) and Table 6's tenth (tau = 2.21), before the surge reaches the far
    wall; its scene and history."""
    scene, ds, _ = _run(tmp_path_factory.mktemp("dam_break"), "dam_break_2d", spacing=0.04,
                        end_time=0.77, output_interval=0.01)
    return scene, ds


def test_dam_break_front_against_martin_moyce(dam_break_a25):
    scene, ds = dam_break_a25
    T, Z = _surge_front(scene, ds)
    ref = read_reference_csv("martin_moyce_1952_n2_2_front_table2.csv")
    simulated = np.interp(ref["T"], T, Z)
    # Within 0.4 a of the measured front over the whole table (T = 0.41 .. 3.33), with no
    # gate-release time shift. Measured here (the scene's alpha = 0.01): 0.33 a; from
    # T = 0.84 on the run leads by a near-constant 0.15-0.33 a at the measured speed, the
    # delay of M&M's gate and floor (alpha = 0.1 stayed within 0.15 a only by being slow).
    assert np.max(np.abs(simulated - ref["Z"])) < 0.4
    # The established surge, dZ/dT over T in [1.5, 3]: within 5% of M&M's (measured: 0.8%
    # slower; alpha = 0.1 was 11% slower, which this catches).
    late = (ref["T"] >= 1.5) & (ref["T"] <= 3.0)
    measured = np.polyfit(ref["T"][late], ref["Z"][late], 1)[0]
    speed = np.polyfit(ref["T"][late], simulated[late], 1)[0]
    assert speed == pytest.approx(measured, rel=0.05)


def test_dam_break_residual_height_against_martin_moyce(dam_break_a25):
    scene, ds = dam_break_a25
    tau, H = _residual_height(scene, ds)
    ref = read_reference_csv("martin_moyce_1952_n2_2_residual_height_table6.csv")
    reached = ref["tau"] <= tau[-1]
    assert reached.sum() == 10
    miss = np.interp(ref["tau"][reached], tau, H) - ref["H"][reached]
    # Within 0.045 x 2a at each of Table 6's first ten points (tau = 0.56 .. 2.21).
    # Measured (the scene's alpha = 0.01): at most 0.009 to tau = 1.84, then 0.027 and
    # 0.032 high; with alpha = 0.1 the column drained too slowly, 0.102 high at tau = 2.21.
    assert np.max(np.abs(miss)) < 0.045


# ---- Taylor-Green -----------------------------------------------------------------------

def _taylor_green_amplitude(ds):
    """Amplitude of the Taylor-Green mode in the particle velocities, over frames.

    The least-squares projection ``U(t) = sum_a v_a . phi(x_a) / sum_a |phi(x_a)|^2`` onto
    the exact mode ``phi = (-cos 2 pi x sin 2 pi y, sin 2 pi x cos 2 pi y)``: a field-wide
    measure, where the maximum speed is one particle's and noisy by several per cent.
    """
    x, v = ds.position.values, ds.velocity.values
    k = 2 * math.pi
    phi = np.stack([-np.cos(k * x[..., 0]) * np.sin(k * x[..., 1]),
                    np.sin(k * x[..., 0]) * np.cos(k * x[..., 1])], axis=-1)
    return (v * phi).sum(axis=(1, 2)) / (phi * phi).sum(axis=(1, 2))


def test_taylor_green_decay_nx50(tmp_path):
    # The paper's scheme at nx = 50 (PySPH's example size) to t = 1, Re = 100, with the
    # scene's particle shifting (the scene itself declares the corrected scheme, below).
    _, ds, _ = _run(tmp_path, "taylor_green_2d", spacing=0.02, end_time=1.0,
                    output_interval=0.1, **{"numerics.scheme": "paper"})
    t = ds.time.values
    amplitude = _taylor_green_amplitude(ds)
    exact = np.exp(-8 * math.pi**2 * t / 100.0)
    # Measured: the amplitude loses 6.2% between t = 0.1 and 0.2 (while the lattice
    # reorganises around the stagnation points) and then stays 6.2-6.4% below the exact
    # decay to t = 1; without shifting it is 70% low by t = 0.5. Tolerance 8%.
    assert np.max(np.abs(amplitude / exact - 1.0)) < 0.08
    # After that transient the decay rate is the viscous one: fitted over t in [0.3, 1],
    # within 2% of 8 pi^2 / Re (measured: 0.1%). This is what the viscosity model controls.
    late = t >= 0.3 - 1e-9
    rate = -np.polyfit(t[late], np.log(amplitude[late]), 1)[0]
    assert rate == pytest.approx(8 * math.pi**2 / 100.0, rel=0.02)


@pytest.mark.slow
def test_taylor_green_one_percent_target(tmp_path):
    """The scene's corrected scheme at nx = 50 to t = 2: the mode amplitude within 1% of
    the exact decay over every frame (measured 0.63% at t = 2, growing steadily: the
    discrete viscosity is slightly low), where the paper's scheme ends 6% low."""
    _, ds, _ = _run(tmp_path, "taylor_green_2d", spacing=0.02, end_time=2.0,
                    output_interval=0.1)
    exact = np.exp(-8 * math.pi**2 * ds.time.values / 100.0)
    assert np.max(np.abs(_taylor_green_amplitude(ds) / exact - 1.0)) < 0.01


# ---- conservation -----------------------------------------------------------------------

def test_mass_exact_and_momentum_conserved_in_periodic_box(tmp_path):
    # Taylor-Green with the paper's scheme, a uniform drift and artificial viscosity
    # switched on too: every pair force is antisymmetric, so sum m v stays at its initial
    # value to round-off. (The corrected scheme trades this exactness for consistency:
    # docs/method.md §1.)
    paper = {"numerics.scheme": "paper", "numerics.alpha": 0.1}
    scene = solver.load_scene("taylor_green_2d", spacing=0.05, end_time=0.2,
                              output_interval=0.05, **dict(paper, **{"numerics.xsph_eps": 0.5}))
    scene_drift = solver.load_scene(
        "taylor_green_2d", spacing=0.05, end_time=0.2, output_interval=0.05,
        overrides=dict(paper, **{"block.0.velocity": [0.3, -0.2]}))
    for sc in (scene, scene_drift):
        out = tmp_path / "tg.nc"
        solver.run(sc, out, progress=False, overwrite=True)  # the second replaces the first
        ds = open_history(out)
        m = ds.mass.values
        mom = np.einsum("p,tpk->tk", m, ds.velocity.values)
        scale = np.sum(m) * 1.0  # total mass times U
        # Round-off: ~1e-16 per pair sum, times steps and particles: far below 1e-10.
        assert np.max(np.abs(mom - mom[0])) < 1e-10 * scale
        # Mass is a particle property and never changes; summation density integrates to it.
        assert np.all(np.isfinite(m)) and np.sum(m) == pytest.approx(
            1000.0 * 1.0, rel=0.03)


# ---- instability ------------------------------------------------------------------------

def test_unstable_run_stops_with_clear_error_and_valid_file(tmp_path):
    scene = solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.5,
                              output_interval=0.01, **{"numerics.dt": 0.01})
    out = tmp_path / "unstable.nc"
    with pytest.raises(solver.SimulationError, match=r"CFL.*step 0.*t = 0"):
        solver.run(scene, out, progress=False)
    ds = open_history(out)  # valid, with the last good state
    assert ds.sizes["time"] >= 1
    assert np.all(np.isfinite(ds.position.values))


def test_escaping_particles_stop_the_run(tmp_path):
    # A block thrown upwards fast enough to leave the domain before the end.
    scene = solver.load_scene(
        "still_water_2d", spacing=0.1, end_time=0.3, output_interval=0.05,
        overrides={"block.0.velocity": [0.0, 8.0], "block.0.pressure": "zero"})
    out = tmp_path / "escape.nc"
    with pytest.raises(solver.SimulationError, match="left the domain"):
        solver.run(scene, out, progress=False)
    ds = open_history(out)
    assert ds.sizes["time"] >= 2


def test_still_water_at_a_spacing_that_does_not_divide_the_tank(tmp_path):
    # 0.5 m / 0.03 m is not whole: the far walls snap to the lattice (geometry docs). Before
    # that fix the walls had a hole along their far edges and the water fell through it.
    _, ds, _ = _run(tmp_path, "still_water_3d", spacing=0.03, end_time=0.15,
                    output_interval=0.05, **{"numerics.gravity_ramp_time": 0.0,
                                             "block.0.pressure": "hydrostatic"})
    fluid = ds.kind.values == 0
    x = ds.position.values[:, fluid]
    assert x[..., 2].min() >= 0.0
    # Still: mean speed under 0.5% of sqrt(g H) (measured 0.1%).
    speed = np.linalg.norm(ds.velocity.values[:, fluid], axis=-1).mean(axis=1)
    assert speed.max() < 0.005 * math.sqrt(G * 0.3)


def test_float32_is_an_explicit_option_that_tracks_float64(tmp_path):
    fronts = {}
    for precision in ("float64", "float32"):
        scene, ds, _ = _run(tmp_path, "dam_break_2d", spacing=0.1, end_time=0.3,
                            output_interval=0.05,
                            **{"numerics.precision": precision})
        assert ds.position.dtype == np.dtype(precision)
        fronts[precision] = _surge_front(scene, ds)[1]
    # Same surge front within 2% of a: float32 round-off (1e-7) grows through the
    # collapse but stays far below the resolution (a/dx = 10).
    np.testing.assert_allclose(fronts["float32"], fronts["float64"], atol=0.02)
