"""solver.run_loop: the stops a run steps to, the frames it writes, how it stops."""

import warnings

import pytest
from _run_fakes import FakeOutput, FakeStepper, fake_scene

from solver.integrator import SimulationError
from solver.run_interrupt import SigintLatch
from solver.run_loop import StepLoop, schedule


class Stage:
    """A stage that stops the steps at ``times`` and counts its calls."""

    provisional_output = False

    def __init__(self, times=()):
        self.stop_times, self.stops, self.steps = times, [], 0

    def at_stop(self, t, stepper, output):
        self.stops.append(round(t, 12))

    def after_step(self, stepper):
        self.steps += 1

    def report(self, output):
        return "stage done"


def _loop(scene, stepper, stages=()):
    return StepLoop(scene, stepper, list(stages), progress=False)


def test_schedule_lands_on_every_frame_and_stage_time():
    stops, frames = schedule(fake_scene(0.1, 0.05), [Stage((0.03, 0.0))])
    assert stops == pytest.approx([0.03, 0.05, 0.1], abs=1e-15)
    assert sorted(frames) == pytest.approx([0.0, 0.05, 0.1], abs=1e-15)


def test_schedule_ends_with_a_frame_at_an_end_time_between_intervals():
    stops, frames = schedule(fake_scene(0.12, 0.05), [])
    assert stops == pytest.approx([0.05, 0.1, 0.12], abs=1e-15)
    assert len(frames) == 4


def test_the_loop_writes_a_frame_at_each_frame_time_and_calls_the_stages():
    stepper, output, stage = FakeStepper(dt=0.02), FakeOutput(), Stage((0.03,))
    loop = _loop(fake_scene(0.1, 0.05), stepper, [stage])
    loop.run(output, SigintLatch())
    assert [t for t, _ in output.writes] == [0.0, 0.05, 0.1]
    assert all(check for _, check in output.writes)
    assert stage.stops == [0.0, 0.03, 0.05, 0.1]
    # 0 -> 0.02 -> 0.03 (stage) -> 0.05 -> 0.07 -> 0.09 -> 0.1: six steps
    assert stepper.step_count == stage.steps == 6
    assert loop.dt_min == pytest.approx(0.01) and loop.dt_max == pytest.approx(0.02)
    assert loop.particle_steps == 6 * 4
    assert loop.status == "completed" and loop.message == "stage done"


def test_max_steps_stops_the_loop_at_the_next_stop_with_a_message():
    stepper, output = FakeStepper(dt=0.02), FakeOutput()
    loop = _loop(fake_scene(1.0, 0.05, max_steps=3), stepper)
    loop.run(output, SigintLatch())
    assert stepper.step_count == 3  # 0.02, 0.04, 0.05: the stop after the third step
    assert "stopped at numerics.max_steps = 3" in loop.message
    assert [t for t, _ in output.writes] == [0.0, 0.05]


def test_an_unstable_step_writes_the_last_good_state_unchecked_and_raises():
    stepper, output = FakeStepper(dt=0.02, fail_at=4), FakeOutput()
    loop = _loop(fake_scene(0.2, 0.05), stepper)
    with pytest.raises(SimulationError, match="blew up"):
        loop.run(output, SigintLatch())
    assert loop.status == "unstable" and "blew up" in loop.message
    assert output.writes == [(0.0, True), (0.05, True), (0.07, False)]


def test_a_resumed_loop_starts_after_its_last_frame():
    stepper, output = FakeStepper(dt=0.05), FakeOutput()
    stepper.time, stepper.step_count = 0.05, 1
    loop = _loop(fake_scene(0.1, 0.05), stepper)
    loop.run(output, SigintLatch(), resumed_at=0.05)
    assert output.writes == [(0.1, True)]
    assert loop.last_written_step == 2


def test_mach_warning_is_given_once():
    stepper, output = FakeStepper(dt=0.02, vmax=2.0), FakeOutput()
    loop = _loop(fake_scene(0.1, 0.05, c_s=10.0), stepper)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loop.run(output, SigintLatch())
    assert len([w for w in caught if "Mach 0.2" in str(w.message)]) == 1
    assert loop.message.count("warning: |v|max = 2 m/s") == 1


def test_the_summary_reports_the_loop():
    stepper = FakeStepper(dt=0.02)
    loop = _loop(fake_scene(0.1, 0.05), stepper)
    loop.run(FakeOutput(), SigintLatch())
    loop.close()
    summary = loop.summary("out.nc", "cpu", 3, 0.0, 1.5, 2)
    assert (summary.status, summary.steps, summary.frames) == ("completed", 6, 3)
    assert summary.simulated_time == pytest.approx(0.1)
    assert summary.dt_min == pytest.approx(0.01) and summary.threads == 2
    assert summary.stage_seconds == {"forces": 0.5}
