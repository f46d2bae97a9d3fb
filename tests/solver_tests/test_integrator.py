"""The stepper (solver.integrator): its time-step control, its stages chosen from the scene,
its records and its predictor-corrector, against hand-computed answers.

- :meth:`Stepper.stable_dt` is the smallest of the CFL, force and viscous limits (module
  docstring of solver.integrator), each the minimum in turn on a hand state; the factors
  are read from the scene, not pinned here;
- :meth:`Stepper.choose_dt` lands on the output time without a sliver of a step, refuses a
  fixed step whose Courant number exceeds one, and stops a collapsed step;
- the stages and records follow the scheme and the backend;
- one step of a uniform stream under constant gravity in a periodic box (no pressure
  gradient on the lattice) is the exact solution ``x + dt v + dt^2 g / 2``, ``v + dt g``:
  the predictor-corrector is second order, and exact for a constant acceleration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_pair_terms import CASES as PAIR_CASES

import solver
from solver.backends.cpu_ops import CpuOps
from solver.backends.passes import CorrectedTerms, PairTerms
from solver.core.schema import KIND_FLUID, KIND_TRACER
from solver.geometry import build_particles
from solver.integrator import (
    CORRECTED_ETA2,
    DELTA,
    FROM_OPS,
    SimulationError,
    StageTimers,
    Stepper,
)

#: A dam break of 50 fluid particles behind one layer of walls.
DAM = PAIR_CASES["dam_break_2d"][1]

#: 64 particles in the periodic unit box.
TINY = {"spacing": 0.125, "neighbours": 16}

#: A uniform stream in the periodic box under constant gravity, no shifting, no smoothing.
STREAM = dict(TINY, **{"numerics.scheme": "paper", "block.0.velocity_field": "uniform",
                       "block.0.velocity": [1.0, 0.5], "block.0.pressure": "zero",
                       "gravity.g": [0.0, -2.0], "numerics.shifting": 0.0,
                       "fluid.viscosity": 0.0})


def stepper_of(name="taylor_green_2d", overrides=TINY, backend="cpu"):
    scene = solver.load_scene(name, overrides)
    return Stepper(scene, build_particles(scene), backend)


# ---- time-step control ------------------------------------------------------------------


def limits(stepper):
    """The three limits of the module docstring, by hand from the scene."""
    nm, fl, h = stepper.scene.numerics, stepper.scene.fluid, stepper.kernel.h
    cfl = nm.cfl * h / (fl.c_s + stepper.vmax)
    force = nm.force_factor * math.sqrt(h / stepper.amax) if stepper.amax > 0 else math.inf
    viscous = nm.viscous_factor * h * h / fl.viscosity if fl.viscosity > 0 else math.inf
    return cfl, force, viscous


@pytest.mark.parametrize("which", ["cfl", "force", "viscous"])
def test_stable_dt_is_the_smallest_limit(which):
    """Each limit is made the smallest in turn: ``stable_dt`` is it, to the last bit."""
    nu = {"cfl": 1e-6, "force": 1e-6, "viscous": 2.0}[which]
    stepper = stepper_of(overrides=dict(TINY, **{"fluid.viscosity": nu}))
    stepper.vmax, stepper.amax = {"cfl": (5.0, 1.0), "force": (0.0, 1e6),
                                  "viscous": (0.0, 0.0)}[which]
    cfl, force, viscous = limits(stepper)
    expected = {"cfl": cfl, "force": force, "viscous": viscous}[which]
    assert expected == min(cfl, force, viscous)
    assert sorted((cfl, force, viscous))[1] > 1.5 * expected  # the others do not decide
    assert stepper.stable_dt() == expected


def test_stable_dt_without_acceleration_or_viscosity_is_the_cfl_limit():
    stepper = stepper_of(overrides=dict(TINY, **{"fluid.viscosity": 0.0}))
    stepper.vmax, stepper.amax = 2.0, 0.0
    nm, h = stepper.scene.numerics, stepper.kernel.h
    assert stepper.stable_dt() == nm.cfl * h / (stepper.scene.fluid.c_s + 2.0)
    assert stepper.dt_limits() == {"cfl": stepper.stable_dt(), "force": math.inf,
                                   "viscous": math.inf, "shifting": math.inf}


def test_dt_limits_name_each_limit():
    stepper = stepper_of()
    stepper.vmax, stepper.amax = 3.0, 40.0
    # The scene's corrected scheme caps its shift: no shifting limit.
    assert stepper.dt_limits() == dict(zip(("cfl", "force", "viscous", "shifting"),
                                           (*limits(stepper), math.inf)))


def test_fickian_shifting_limits_the_step():
    """Under the paper scheme the shift A h |v| dt grad C is an explicit diffusion: the
    step is at most SHIFT_DIFFUSION_NUMBER h / (A |v|max) (docs/method.md §1, "Time
    step"); at A = 10, |v| = 1 it is below the CFL limit at cfl 0.5 and sets the step."""
    from solver.integrator import SHIFT_DIFFUSION_NUMBER

    stepper = stepper_of(overrides=dict(TINY, **{"numerics.scheme": "paper",
                                                 "numerics.shifting": 10.0}))
    stepper.vmax, stepper.amax = 1.0, 0.0
    h = stepper.kernel.h
    expected = SHIFT_DIFFUSION_NUMBER * h / (10.0 * 1.0)
    assert stepper.dt_limits()["shifting"] == expected
    assert stepper.dt_limits()["cfl"] > 1.5 * expected
    assert stepper.stable_dt() == expected


@pytest.mark.parametrize(("remaining", "fraction"),
                         [(10.0, None), (1.5, None), (1.2, 0.6), (1.0, 1.0), (0.7, 0.7)])
def test_choose_dt_lands_on_the_output_time(remaining, fraction):
    """Within 1.5 stable steps of ``t_limit``: the whole remainder if it fits in one step,
    else half of it (no sliver after it); farther away: the stable step."""
    stepper = stepper_of()
    stepper.vmax, stepper.amax = 1.0, 10.0  # at t = 0: t_limit - t is remaining * dt exactly
    dt = stepper.stable_dt()
    chosen = stepper.choose_dt(remaining * dt)
    expected = dt if fraction is None else fraction * dt
    assert chosen == expected


def test_successive_steps_reach_the_output_time_exactly():
    stepper = stepper_of()
    stepper.vmax, stepper.amax = 1.0, 10.0
    dt, t_limit = stepper.stable_dt(), 0.0137
    steps = []
    while stepper.time < t_limit:
        steps.append(stepper.choose_dt(t_limit))
        stepper.time += steps[-1]
    assert len(steps) == math.ceil(t_limit / dt)
    assert stepper.time == pytest.approx(t_limit, rel=1e-15)
    assert min(steps) >= 0.5 * dt and max(steps) <= dt


def test_a_fixed_step_is_kept_until_its_courant_number_exceeds_one():
    stepper = stepper_of(overrides=dict(TINY, **{"numerics.dt": 1e-3}))
    fl, h = stepper.scene.fluid, stepper.kernel.h
    assert stepper.choose_dt(1e-4) == 1e-3  # a fixed step does not shorten to t_limit
    stepper.vmax = h / 1e-3 - fl.c_s + 1.0  # Courant (c_s + vmax) dt / h just above 1
    with pytest.raises(SimulationError, match="CFL condition violated") as err:
        stepper.choose_dt(1.0)
    assert "numerics.dt = 0.001" in str(err.value)
    assert err.value.step == 0


def test_a_collapsed_step_stops_the_run():
    stepper = stepper_of()
    stepper.vmax, stepper.amax = 1e20, 1e30
    with pytest.raises(SimulationError, match="time step collapsed"):
        stepper.choose_dt(1.0)


# ---- the stages and records chosen from the scene ---------------------------------------


@pytest.mark.parametrize(("name", "overrides", "backend", "stages"), [
    ("taylor_green_2d", dict(TINY, **{"numerics.scheme": "paper"}), "cpu",
     ["neighbours", "density", "forces"]),
    ("taylor_green_2d", TINY, "cpu", ["neighbours", "density", "correction", "forces"]),
    ("taylor_green_2d", dict(TINY, **{"numerics.scheme": "delta"}), "cpu",
     ["neighbours", "density", "forces"]),
    ("taylor_green_2d", dict(TINY, **{"numerics.scheme": "delta"}), "cpu-gather",
     ["neighbours", "density", "continuity", "forces"]),
    ("dam_break_2d", DAM, "cpu",
     ["neighbours", "density", "walls", "forces", "gravity"]),
])
def test_stages_follow_the_scene_and_the_backend(name, overrides, backend, stages):
    stepper = stepper_of(name, overrides, backend)
    assert [n for n, _ in stepper.stages] == stages
    # the delta scheme's density stage is the equation of state of the carried density
    density = dict(stepper.stages)["density"]
    assert density is (stepper._equation_of_state if stepper.continuity else stepper._density)


def test_records_of_each_scheme():
    delta = stepper_of(overrides=dict(TINY, **{"numerics.scheme": "delta"}))
    corrected = stepper_of()
    h, fl = delta.kernel.h, delta.scene.fluid
    assert isinstance(delta._pair_record, PairTerms)
    assert delta.diffusion == DELTA * h * fl.c_s
    assert delta._continuity_record.enabled  # the CPU sums the rate in its force pass
    gather = stepper_of(overrides=dict(TINY, **{"numerics.scheme": "delta"}),
                        backend="cpu-gather")
    assert not gather._continuity_record.enabled and gather._continuity_record.diffusion == 0
    pair = corrected._pair_record
    assert isinstance(pair, CorrectedTerms)
    assert pair.eta2 == CORRECTED_ETA2 * h * h and pair.diffusion == corrected.diffusion
    assert stepper_of(overrides=dict(TINY, **{"numerics.scheme": "paper"})).diffusion == 0.0


def test_continuity_records_the_hydrostatic_density_slope():
    stepper = stepper_of("dam_break_2d", dict(DAM, **{"numerics.scheme": "delta"}))
    fl = stepper.scene.fluid
    expected = -fl.rho0 / fl.c_s**2 * np.array([*stepper.scene.gravity, 0.0])
    np.testing.assert_array_equal(stepper._continuity_record.hydrostatic, expected)


def test_a_carried_density_starts_at_the_masses_density():
    stepper = stepper_of("dam_break_2d", dict(DAM, **{"numerics.scheme": "delta"}))
    fluid = stepper.kind == KIND_FLUID
    np.testing.assert_array_equal(stepper.density[fluid], stepper.mass[fluid] / stepper.volume)
    assert np.all(stepper.density[~fluid] == stepper.scene.fluid.rho0)
    paper = stepper_of("dam_break_2d", DAM)
    assert np.all(paper.density == paper.scene.fluid.rho0)


def test_gravity_ramps_as_half_a_cosine():
    stepper = stepper_of("dam_break_2d", dict(DAM, **{"numerics.gravity_ramp_time": 0.4,
                                                 "block.0.pressure": "zero"}))
    g = np.array([*stepper.scene.gravity, 0.0])
    for t, scale in ((0.0, 0.0), (0.1, 0.5 * (1 - math.cos(math.pi / 4))), (0.2, 0.5),
                     (0.4, 1.0), (3.0, 1.0)):
        stepper.time = t
        stepper._ramp_gravity()
        np.testing.assert_allclose(stepper.gravity, scale * g, rtol=1e-15, atol=0.0)
        assert stepper._fluid.gravity is stepper.gravity  # the passes read this array
        np.testing.assert_allclose(stepper._continuity_record.hydrostatic,
                                   -stepper.scene.fluid.rho0 / stepper.scene.fluid.c_s**2
                                   * scale * g, rtol=1e-15, atol=0.0)


def test_the_state_is_the_backends():
    """The stepper reads its arrays from its ops: writing one through the stepper writes
    the backend's (tests and solver.resume do)."""
    scene = solver.load_scene("taylor_green_2d", {"spacing": 0.125, "neighbours": 16})
    stepper = Stepper(scene, build_particles(scene))
    assert isinstance(stepper.ops, CpuOps)
    for name in ("position", "velocity", "density", "mass", "acceleration"):
        assert getattr(stepper, name) is getattr(stepper.ops, name)
    stepper.initialise()
    stepper.density[:] = 7.0
    assert np.all(stepper.ops.density == 7.0)
    with pytest.raises(AttributeError):
        stepper.no_such_attribute  # noqa: B018


def test_from_ops_reads_the_backends_internals():
    stepper = stepper_of()
    stepper.initialise()  # the list and the pair blocks exist
    held = [name for name in FROM_OPS if hasattr(stepper.ops, FROM_OPS[name])]
    assert {"position", "_nbr", "_corr_matrix", "_shift_grad_c", "_particles"} <= set(held)
    for mine in FROM_OPS:
        if mine in held:  # the same array, or the same bound method
            ours, theirs = getattr(stepper, mine), getattr(stepper.ops, FROM_OPS[mine])
            assert ours is theirs or (callable(ours) and ours == theirs), mine
        else:  # an array of another scheme
            with pytest.raises(AttributeError):
                getattr(stepper, mine)


def test_no_backend_subclasses_the_stepper():
    from solver.backends import cuda
    from solver.backends.cpu_gather import CpuGatherOps

    for ops in (CpuOps, cuda.CudaOps, CpuGatherOps):
        assert not issubclass(ops, Stepper)
    assert Stepper.__mro__ == (Stepper, object)


def test_stage_timers_add_up():
    timers = StageTimers()
    timers.add("forces", 0.5)
    timers.add("forces", 0.25)
    timers.add("density", 1.0)
    assert timers.seconds == {"forces": 0.75, "density": 1.0}
    timers.reset()
    assert timers.seconds == {}


# ---- particles, frames, counts ----------------------------------------------------------


def test_added_tracers_join_the_stages_and_the_frame_is_in_id_order():
    stepper = stepper_of()
    n = stepper.counts()["total"]
    assert "tracers" not in dict(stepper.stages)
    stepper.add_particles([1000, 999], [[0.3, 0.3], [0.6, 0.6]], np.zeros((2, 2)),
                          [0.0, 0.0], [KIND_TRACER, KIND_TRACER])
    assert stepper.counts() == {"fluid": n, "boundary": 0, "tracer": 2, "total": n + 2}
    assert [name for name, _ in stepper.stages][-1] == "tracers"
    rows, x = stepper.rows_of_kind(KIND_TRACER)
    np.testing.assert_array_equal(stepper.ids_of(rows), [1000, 999])
    np.testing.assert_array_equal(x, [[0.3, 0.3], [0.6, 0.6]])
    ids, position, *_ = stepper.frame()
    assert np.all(np.diff(ids) > 0) and ids[-1] == 1000
    np.testing.assert_array_equal(position[-2:], [[0.6, 0.6], [0.3, 0.3]])
    assert stepper._list_origin is None  # the next step rebuilds the list


# ---- the predictor-corrector -------------------------------------------------------------


def test_one_step_is_exact_for_a_uniform_stream_under_constant_gravity():
    """``a = g`` on the periodic lattice (no pressure gradient): the predictor-corrector
    gives ``x + dt v + dt^2 g / 2`` and ``v + dt g`` (module docstring's formulas, exact
    for a constant acceleration), wrapped into the box; ``vmax`` and ``amax`` become the
    new state's."""
    stepper = stepper_of(overrides=STREAM)
    stepper.initialise()
    g, ids0 = np.array(stepper.scene.gravity), stepper.ids.copy()
    x0 = stepper.position[np.argsort(ids0)].copy()
    v0 = stepper.velocity[np.argsort(ids0)].copy()
    assert stepper.amax == pytest.approx(np.linalg.norm(g), rel=1e-9)
    assert stepper.vmax == pytest.approx(np.linalg.norm(v0[0]), rel=1e-12)
    stable = stepper.stable_dt()
    dt = stepper.step(1.0)
    assert dt == stable
    assert stepper.time == dt and stepper.step_count == 1
    ids, x, v, *_ = stepper.frame()
    np.testing.assert_array_equal(ids, np.sort(ids0))
    expected = np.mod(x0 + dt * v0 + 0.5 * dt * dt * g, 1.0)
    np.testing.assert_allclose(x, expected, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(v, v0 + dt * g, rtol=0.0, atol=1e-10)
    assert stepper.vmax == pytest.approx(np.linalg.norm(v0[0] + dt * g), rel=1e-10)

