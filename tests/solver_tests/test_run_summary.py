"""solver.run_summary: the summary of a run however it ends, and its words."""

import json
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import pytest
from _run_fakes import FakeOutput, FakeStepper, fake_scene

from solver.integrator import SimulationError
from solver.run_loop import StepLoop
from solver.run_summary import Report, RunSummary, frames_left, join_message


def _summary(**changes):
    values = dict(scene="s", out="o.nc", backend="cpu", status="completed",
                  particles={"total": 3000, "fluid": 2000, "boundary": 1000}, steps=1234,
                  frames=5, simulated_time=0.5, wall_seconds=2.0, compile_seconds=1.0,
                  stepping_seconds=1.0, particle_steps_per_second=3.7e6, dt_min=1e-4,
                  dt_max=2e-4, smoothing_length=0.01, threads=2, neighbour_list_builds=7,
                  stage_seconds={"forces": 3.0, "density": 1.0}, message="note")
    values.update(changes)
    return RunSummary(**values)


def test_the_text_says_what_the_run_did():
    text = str(_summary())
    assert text.splitlines()[0] == "completed: scene 's' -> o.nc"
    assert "3,000 (2,000 fluid, 1,000 boundary)" in text
    assert "1,234 to t = 0.5 s" in text and "7 neighbour-list builds" in text
    assert "forces 75%, density 25%" in text
    assert text.endswith("  note")


def test_the_json_holds_every_field(tmp_path):
    path = tmp_path / "new" / "summary.json"
    _summary().to_json(path)
    assert json.loads(path.read_text()) == asdict(_summary())


def test_messages_join_with_semicolons_and_skip_empty_parts():
    assert join_message("", "b") == "b"
    assert join_message("a", "") == "a"
    assert join_message("a", "b") == "a; b"


def test_frames_left_says_where_the_frames_are():
    fresh = SimpleNamespace(out=Path("o.nc"), kept=None)
    assert frames_left(0, fresh) == "no frame written, o.nc untouched"
    assert frames_left(3, fresh) == "3 frames in o.nc"
    rerun = SimpleNamespace(out=Path("o.nc"), kept=Path("o.partial.nc"))
    assert frames_left(2, rerun).startswith("2 frames in o.partial.nc; o.nc, which it was")


def _report(tmp_path, summary_json=None):
    loop = StepLoop(fake_scene(), FakeStepper(), [], progress=False)
    output = FakeOutput()
    output.destination = SimpleNamespace(out=tmp_path / "o.nc", kept=None)
    options = SimpleNamespace(backend="cpu", summary_json=summary_json)
    return Report(loop, output, options, (0.0, 0.5, 1)), loop


def test_an_interrupted_run_is_reported_and_the_summary_attached(tmp_path):
    report, loop = _report(tmp_path, summary_json=tmp_path / "s.json")
    with pytest.raises(KeyboardInterrupt) as caught, report:
        raise KeyboardInterrupt
    assert report.summary.status == "interrupted"
    assert report.summary.message.startswith("interrupted at step 0, t = 0 s; no frame")
    assert caught.value.summary is report.summary
    assert json.loads((tmp_path / "s.json").read_text())["status"] == "interrupted"


def test_a_failed_run_says_why_and_an_unstable_one_keeps_its_status(tmp_path):
    report, _ = _report(tmp_path)
    with pytest.raises(OSError), report:
        raise OSError("the disk\n went away")
    assert report.summary.status == "failed"
    assert "stopped: the disk went away; no frame written" in report.summary.message
    report, loop = _report(tmp_path)
    loop.status = "unstable"
    with pytest.raises(SimulationError), report:
        raise SimulationError("blew up", 3, 0.1)
    assert report.summary.status == "unstable"
