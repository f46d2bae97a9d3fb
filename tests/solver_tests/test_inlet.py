"""The inlet (solver.inlet): layer-by-layer injection, closing, births in the history.

Small 2D tanks filled by a slot jet, so each run takes seconds.
"""

import math

import numpy as np
import pytest

import flowstruct
import solver
from solver.geometry import build_particles
from solver.inlet import Inlet, layer_offsets
from solver.scene import SceneError

TANK = """
dimension = 2
spacing = 0.05
end_time = {end_time}
output_interval = 0.05

[fluid]
c_s = 20.0
clamp_negative_pressure = true

[numerics]
alpha = 0.3

[gravity]
g = [0.0, -9.81]

[domain]
lower = [-0.3, -0.3]
upper = [1.3, 1.3]

[[block]]
lower = [0.0, 0.0]
upper = [1.0, 0.1]
pressure = "hydrostatic"

[[wall]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
faces = ["-x", "+x", "-y"]

[inlet]
centre = [0.5, 0.6]
direction = [0.0, -1.0]
diameter = 0.2
speed = 1.0
{close}
"""


def _scene(tmp_path, close="close_level = 0.2", end_time=0.6, name="tank"):
    path = tmp_path / f"{name}.toml"
    path.write_text(TANK.format(close=close, end_time=end_time))
    return solver.load_scene(path)


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A tank filled from 0.1 m to 0.2 m by a 0.2 m slot at 1 m/s, then 0.15 s more."""
    tmp = tmp_path_factory.mktemp("inlet")
    scene = _scene(tmp, end_time=0.6)
    out = tmp / "tank.nc"
    summary = solver.run(scene, out, progress=False)
    return scene, flowstruct.open_history(out).load(), summary


def _inlet_ids(ds, scene):
    n_scene = len(build_particles(scene).id)
    return ds.particle.values >= n_scene


def test_layer_offsets_disc_and_slot():
    # A slot of width 4 dx: 4 sites, centred on the axis and normal to the jet.
    slot = layer_offsets(0.2, 0.05, [0.0, -1.0])
    np.testing.assert_allclose(np.sort(slot[:, 0]), [-0.075, -0.025, 0.025, 0.075])
    np.testing.assert_allclose(slot[:, 1], 0.0, atol=1e-15)
    # A disc of diameter 10 dx: about pi 25 sites, all within the radius, in the plane.
    disc = layer_offsets(1.0, 0.1, [0.0, 0.0, -1.0])
    assert abs(len(disc) - math.pi * 25) < 0.1 * math.pi * 25
    assert np.all(np.linalg.norm(disc, axis=1) <= 0.5 + 1e-12)
    np.testing.assert_allclose(disc[:, 2], 0.0, atol=1e-15)


def test_injected_mass_is_count_times_particle_mass(filled):
    scene, ds, _ = filled
    inlet = Inlet(scene, first_id=0, initial_fluid_mass=0.0)
    born = _inlet_ids(ds, scene)
    # Every inlet particle carries the same mass, rho0 V (so summation density gives rho0).
    np.testing.assert_allclose(ds.mass.values[born], inlet.particle_mass, rtol=1e-12)
    exists = np.isfinite(ds.position.values[..., 0])
    for k in range(ds.sizes["time"]):
        n = int(exists[k, born].sum())
        mass = float(ds.mass.values[born & exists[k]].sum())
        assert mass == pytest.approx(n * inlet.particle_mass, rel=1e-12)


def test_layers_follow_the_schedule_then_the_inlet_closes_at_the_level(filled):
    scene, ds, summary = filled
    fluid0 = build_particles(scene)
    m0 = float(fluid0.mass[fluid0.kind == 0].sum())
    inlet = Inlet(scene, first_id=0, initial_fluid_mass=m0)
    born = _inlet_ids(ds, scene)
    assert born.sum() == inlet.capacity
    exists = np.isfinite(ds.position.values[..., 0])[:, born]
    counts = exists.sum(axis=1)
    L, per = inlet.buffer_layers, inlet.per_layer
    t_close = (inlet.layers - L + 1) * scene.spacing / scene.inlet.speed
    for t, n in zip(ds.time.values, counts):
        if t < t_close - 1e-9:
            # Layer k enters once speed t >= (k - L + 1) dx: L + floor(speed t / dx) layers.
            expected = per * (L + math.floor(scene.inlet.speed * t / scene.spacing + 1e-9))
            assert n == expected, t
        else:
            assert n == inlet.capacity
    # Closed on the level: the water at rest would stand at 0.2 m, to within one layer.
    volume = (m0 + inlet.capacity * inlet.particle_mass) / scene.fluid.rho0
    level = volume / 1.0
    assert 0.2 <= level < 0.2 + per * inlet.particle_mass / scene.fluid.rho0 + 1e-12
    assert "closed at t" in summary.message
    closed_at = float(summary.message.split("closed at t = ")[1].split(" s")[0])
    assert inlet.closing_time <= closed_at < inlet.closing_time + 0.02  # one step or so
    # Once born, a particle exists in every later frame (none is removed).
    first = np.argmax(exists, axis=0)
    for j in range(exists.shape[1]):
        assert exists[first[j]:, j].all()


def test_births_are_fill_values_and_kind_fluid(filled):
    scene, ds, _ = filled
    born = _inlet_ids(ds, scene)
    # Inlet particles are fluid in the file (the nozzle state is internal to the solver).
    assert np.all(ds.kind.values[born] == 0)
    late = ds.isel(time=0).position.values[born]
    # At t = 0 only the nozzle's buffer exists; the rest are NaN (data_schema.md).
    assert np.isnan(late).any() and np.isfinite(late).any()
    assert np.isnan(ds.isel(time=0).density.values[born]).sum() == np.isnan(late[:, 0]).sum()


def test_jet_enters_the_tank_and_stays_inside(filled):
    scene, ds, _ = filled
    born = _inlet_ids(ds, scene)
    last = ds.isel(time=-1).position.values[born]
    assert np.all(last[:, 0] > 0.0) and np.all(last[:, 0] < 1.0)
    # By the end most of the jet has fallen below the nozzle exit (y = 0.6).
    assert np.mean(last[:, 1] < 0.6) > 0.9


def test_close_time(tmp_path):
    scene = _scene(tmp_path, close="close_time = 0.12", end_time=0.2, name="timed")
    out = tmp_path / "timed.nc"
    solver.run(scene, out, progress=False)
    ds = flowstruct.open_history(out)
    inlet = Inlet(scene, first_id=0, initial_fluid_mass=0.0)
    # L + floor(speed T / dx) layers: 3 + floor(1.0 * 0.12 / 0.05) = 5 layers.
    assert inlet.layers == inlet.buffer_layers + 2
    born = _inlet_ids(ds, scene)
    assert born.sum() == inlet.capacity
    assert np.isfinite(ds.isel(time=-1).position.values[born]).all()


@pytest.mark.parametrize("close, message", [
    ("close_level = 0.2\nclose_time = 1.0", "at most one of inlet.close_level"),
    ("close_level = 2.0", "above the top of the vessel"),
])
def test_bad_inlet_is_refused_with_its_key(tmp_path, close, message):
    with pytest.raises(SceneError, match=message):
        _scene(tmp_path, close=close)


def test_scene_without_inlet_runs_no_inlet_code(tmp_path, monkeypatch):
    import solver.run_setup

    def refuse(*args, **kwargs):
        raise AssertionError("inlet code ran in a scene without an inlet")

    monkeypatch.setattr(solver.run_setup, "Inlet", refuse)
    monkeypatch.setattr(solver.run_setup, "InletStage", refuse)
    scene = solver.load_scene("still_water_2d",
                              overrides={"spacing": 0.1, "end_time": 0.02,
                                         "output_interval": 0.01})
    summary = solver.run(scene, tmp_path / "still.nc", progress=False)
    assert "inlet" not in summary.particles


def test_open_inlet_runs_to_the_end(tmp_path):
    scene = _scene(tmp_path, close="", end_time=0.12, name="open")
    out = tmp_path / "open.nc"
    summary = solver.run(scene, out, progress=False)
    inlet = Inlet(scene, first_id=0, initial_fluid_mass=0.0)
    assert inlet.closing_time is None and "still open" in summary.message
    # L + floor(speed end_time / dx) layers, every one born by the end.
    assert inlet.layers == inlet.buffer_layers + 2
    ds = flowstruct.open_history(out)
    born = _inlet_ids(ds, scene)
    assert born.sum() == inlet.capacity
    assert np.isfinite(ds.isel(time=-1).position.values[born]).all()


def test_run_stages_are_what_the_scene_declares(tmp_path):
    from solver.inlet import InletStage
    from solver.run_setup import ParticleTable, run_stages
    from solver.tracers import TracerSeeding

    def stages(scene):
        particles = build_particles(scene)
        return run_stages(scene, particles, ParticleTable(particles))

    assert stages(solver.load_scene("still_water_2d", spacing=0.1)) == []
    level = stages(_scene(tmp_path))
    assert [type(s) for s in level] == [InletStage]
    assert level[0].stop_times == () and not level[0].provisional_output
    timed = stages(_scene(tmp_path, close="close_time = 0.3", name="timed"))
    assert timed[0].stop_times == (0.3,)
    path = tmp_path / "both.toml"
    path.write_text(TANK.format(close="", end_time=0.2)
                    + "\n[tracers]\nradius = 0.1\nstart = 0.1\ncore = [0.5, 0.05]\n")
    both = stages(solver.load_scene(path))
    assert [type(s) for s in both] == [InletStage, TracerSeeding]


def test_inlet_stage_reserves_every_particle_it_will_inject(tmp_path):
    from solver.inlet import InletStage
    from solver.run_setup import ParticleTable
    from solver.runner import make_stepper

    scene = _scene(tmp_path)
    particles = build_particles(scene)
    table = ParticleTable(particles)
    stage = InletStage(Inlet(scene, first_id=table.size, initial_fluid_mass=0.0))
    stage.prepare(make_stepper(scene, particles), table)
    inlet = stage.inlet
    assert table.size == len(particles) + inlet.capacity
    assert np.all(table.mass[len(particles):] == inlet.particle_mass)
    assert inlet.created == min(inlet.buffer_layers, inlet.layers)
    assert "still open" in stage.report(None)


def test_inlet_close_time_is_the_fill_level_the_run_closes_on(filled):
    """solver.inlet_close_time, public: the time the notebooks read before running."""
    scene, ds, summary = filled
    assert "inlet_close_time" in solver.__all__
    t_close = solver.inlet_close_time(scene)
    # Mass balance, from the history rather than the schedule: the particles born by
    # t_close (the first frame at or after it) make the water stand 0.2 m high at rest on
    # the 1 m floor, to within one layer (4 particles of rho0 dx^2 each).
    def level(t):
        frame = ds.sel(time=t, method="bfill")
        exists = np.isfinite(frame.position.values[:, 0]) & (frame.kind.values == 0)
        return float(frame.mass.values[exists].sum()) / scene.fluid.rho0 / 1.0

    layer = 4 * scene.spacing**2
    assert 0.2 <= level(t_close) < 0.2 + layer * (1 + 1e-6)
    # One layer earlier (one frame: output_interval = dx / speed) it is not yet full.
    assert level(t_close - scene.spacing / scene.inlet.speed) < 0.2
    # The schedule's times are whole layers: speed t / dx is an integer.
    steps = t_close * scene.inlet.speed / scene.spacing
    assert steps == pytest.approx(round(steps), abs=1e-9)
    # The run closes the inlet at the end of the first step at or after it (steps are
    # well under 0.02 s here).
    closed_at = float(summary.message.split("closed at t = ")[1].split(" s")[0])
    assert t_close <= closed_at < t_close + 0.02


def test_inlet_close_time_of_timed_open_and_no_inlet(tmp_path):
    assert solver.inlet_close_time(_scene(tmp_path, close="close_time = 0.12",
                                          name="timed")) == 0.12
    assert solver.inlet_close_time(_scene(tmp_path, close="", name="open")) is None
    with pytest.raises(ValueError, match=r"scene 'still_water_2d' has no \[inlet\]"):
        solver.inlet_close_time(solver.load_scene("still_water_2d", spacing=0.1))
