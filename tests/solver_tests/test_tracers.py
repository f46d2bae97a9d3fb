"""Passive tracers (solver.tracers): seeded around a core, moved by the interpolated fluid
velocity, acting on nothing, recorded with kind = tracer and their parent's id."""

import numpy as np
import pytest

import flowstruct
import solver

UNIFORM = """
dimension = 2
spacing = 0.05
end_time = 0.1
output_interval = 0.02

[fluid]
c_s = 10.0

[numerics]
alpha = 0.0
xsph_eps = 0.5

[domain]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
periodic = [true, true]

[[block]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
velocity = [0.3, -0.2]

[tracers]
radius = 0.12
start = {start}
core = [0.9, 0.5]
"""


def _run(tmp_path, start=0.0, name="uniform"):
    path = tmp_path / f"{name}.toml"
    path.write_text(UNIFORM.format(start=start))
    out = tmp_path / f"{name}.nc"
    solver.run(solver.load_scene(path), out, progress=False)
    return flowstruct.open_history(out).load()


def test_tracers_are_children_of_the_marked_particles(tmp_path):
    ds = _run(tmp_path)
    tracer = ds.kind.values == 2
    parents = ds.parent.values[tracer]
    assert tracer.sum() > 0 and np.all(ds.kind.values[parents] == 0)
    assert np.all(ds.parent.values[~tracer] == -1)
    np.testing.assert_array_equal(ds.mass.values[tracer], 0.0)
    # Marked: the fluid particles within the radius of the core at the start, and only them.
    x0 = ds.isel(time=0).position.values
    d = np.linalg.norm(x0[ds.kind.values == 0] - [0.9, 0.5], axis=1)
    assert (d <= 0.12).sum() == tracer.sum()
    np.testing.assert_array_equal(x0[tracer], x0[parents])


def test_tracers_move_with_uniform_flow_exactly(tmp_path):
    # Shepard normalisation makes the interpolated velocity exact for uniform flow, so the
    # tracers translate at (0.3, -0.2) m/s (periodic wrap aside) to round-off.
    ds = _run(tmp_path)
    tracer = ds.kind.values == 2
    x0 = ds.isel(time=0).position.values[tracer]
    for k in range(ds.sizes["time"]):
        t = float(ds.time[k])
        expected = (x0 + t * np.array([0.3, -0.2])) % 1.0
        got = ds.isel(time=k).position.values[tracer]
        diff = (got - expected + 0.5) % 1.0 - 0.5
        assert np.abs(diff).max() < 1e-9, t
        velocity = ds.isel(time=k).velocity.values[tracer]
        np.testing.assert_allclose(velocity, np.broadcast_to([0.3, -0.2], velocity.shape),
                                   atol=1e-9)


def test_tracers_do_not_change_the_flow(tmp_path):
    base = solver.load_scene("taylor_green_2d", overrides={
        "spacing": 0.05, "end_time": 0.06, "output_interval": 0.02, "numerics.shifting": 0.0})
    with_tracers = solver.load_scene("taylor_green_2d", overrides={
        "spacing": 0.05, "end_time": 0.06, "output_interval": 0.02, "numerics.shifting": 0.0,
        "tracers.radius": 0.2, "tracers.core": [0.25, 0.25]})
    solver.run(base, tmp_path / "a.nc", progress=False)
    solver.run(with_tracers, tmp_path / "b.nc", progress=False)
    a = flowstruct.open_history(tmp_path / "a.nc").load()
    b = flowstruct.open_history(tmp_path / "b.nc").load()
    fluid = b.kind.values == 0
    n = a.sizes["particle"]
    assert (b.kind.values == 2).sum() > 10
    # Not bitwise: tracers take part in the neighbour-list rebuild test, which can change
    # when the particles are re-sorted and so the order of the sums (round-off only).
    np.testing.assert_allclose(b.position.values[:, :n][:, fluid[:n]],
                               a.position.values[:, fluid[:n]], atol=1e-10)
    np.testing.assert_allclose(b.velocity.values[:, :n][:, fluid[:n]],
                               a.velocity.values[:, fluid[:n]], atol=1e-10)
    # And the tracers follow the Taylor-Green field near their parents. They move with the
    # kernel-smoothed velocity, which at h = 0.058 m on a wavelength-1 m field is a few per
    # cent below the particles' own (about (2 pi h)^2 / 10 = 5%): after 0.06 s at U = 1 m/s
    # they may lag by 5% of 0.06 m; 10% of U t is the bound.
    tracer = b.kind.values == 2
    sep = b.position.values[-1][tracer] - b.position.values[-1][b.parent.values[tracer]]
    assert np.abs(sep).max() < 0.1 * 1.0 * 0.06
    assert np.abs(sep).max() > 0.0  # they are not copies of their parents


def test_tracers_seeded_mid_run_are_missing_before(tmp_path):
    ds = _run(tmp_path, start=0.05, name="late")
    tracer = ds.kind.values == 2
    times = ds.time.values
    x = ds.position.values[:, tracer, 0]
    assert np.isnan(x[times < 0.05 - 1e-9]).all()
    assert np.isfinite(x[times > 0.05 - 1e-9]).all()
    # The provisional and temporary files are gone; the fluid's early frames were copied in.
    assert sorted(p.name for p in tmp_path.iterdir() if "late.nc" in p.name) == ["late.nc"]
    assert np.isfinite(ds.position.values[:, ds.kind.values == 0]).all()
    k = int(np.argmin(np.abs(times - 0.06)))
    parents = ds.parent.values[tracer]
    assert np.abs(ds.position.values[k, tracer] - ds.position.values[k, parents]).max() < 1e-6


def test_missing_core_particle_is_a_clear_error(tmp_path):
    scene = solver.load_scene("taylor_green_2d", overrides={
        "spacing": 0.1, "end_time": 0.02, "output_interval": 0.01,
        "tracers.radius": 0.2, "tracers.core_particle": 10**6})
    with pytest.raises(ValueError, match="tracers.core_particle = 1000000"):
        solver.run(scene, tmp_path / "bad.nc", progress=False)


def test_tracer_scene_needs_exactly_one_core():
    with pytest.raises(solver.SceneError, match="exactly one of tracers.core"):
        solver.load_scene("taylor_green_2d", overrides={"tracers.radius": 0.1})


def test_scene_without_tracers_has_no_tracer_stage():
    from solver.geometry import build_particles
    from solver.integrator import Stepper

    scene = solver.load_scene("taylor_green_2d", overrides={"spacing": 0.1})
    stepper = Stepper(scene, build_particles(scene))
    assert "tracers" not in [name for name, _ in stepper.stages]
    # ... and it appears once tracers are added.
    stepper.add_particles([10**6], [[0.5, 0.5]], [[0.0, 0.0]], [0.0], [2])
    assert "tracers" in [name for name, _ in stepper.stages]


def test_scene_without_tracers_runs_no_tracer_code(tmp_path, monkeypatch):
    import solver.run_setup
    import solver.tracers

    def refuse(*args, **kwargs):
        raise AssertionError("tracer code ran in a scene without tracers")

    monkeypatch.setattr(solver.run_setup, "TracerSeeding", refuse)
    monkeypatch.setattr(solver.tracers, "seed", refuse)
    scene = solver.load_scene("still_water_2d", overrides={"spacing": 0.1, "end_time": 0.02,
                                                           "output_interval": 0.01})
    solver.run(scene, tmp_path / "still.nc", progress=False)
    assert "parent" not in flowstruct.open_history(tmp_path / "still.nc")


def test_tracer_seeding_stage_follows_tracers_start():
    from solver.tracers import TracerSeeding

    at_start = TracerSeeding(solver.load_scene("taylor_green_2d", overrides={
        "tracers.radius": 0.1, "tracers.core": [0.5, 0.5]}))
    assert at_start.stop_times == (0.0,) and not at_start.provisional_output
    later = TracerSeeding(solver.load_scene("taylor_green_2d", overrides={
        "tracers.radius": 0.1, "tracers.core": [0.5, 0.5], "tracers.start": 0.5}))
    assert later.stop_times == (0.5,) and later.provisional_output
