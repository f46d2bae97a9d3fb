"""solver.run_output: a run's history file, its frames, particles born during the run."""

import netCDF4
import numpy as np
import pytest
from _run_fakes import FakeStepper
from test_history import example_attrs

from solver.core.schema import KIND_FLUID, LAYOUT_FRAMES, NO_PARENT
from solver.integrator import SimulationError
from solver.output_file import Destination
from solver.run_output import HistorySpec, Output, scatter
from solver.run_setup import ParticleTable


def _table(n=4):
    from types import SimpleNamespace

    return ParticleTable(SimpleNamespace(id=np.arange(n), mass=np.full(n, 0.5),
                                         kind=np.full(n, KIND_FLUID)))


def _spec(**changes):
    values = dict(dimension=2, attrs=example_attrs(2), title="test", layout=LAYOUT_FRAMES,
                  state_attributes=lambda stepper: {"resume_step": stepper.step_count})
    values.update(changes)
    return HistorySpec(**values)


def test_scatter_puts_values_at_their_ids_and_nan_elsewhere():
    out = scatter(np.array([2, 0]), np.array([5.0, 7.0]), (4,))
    assert out[[0, 2]].tolist() == [7.0, 5.0] and np.isnan(out[[1, 3]]).all()


def test_frames_go_to_out_with_the_state_attributes(tmp_path):
    out, stepper = tmp_path / "run.nc", FakeStepper()
    with Destination(out) as destination, Output(destination, _table(), _spec()) as output:
        output.write(stepper)
        stepper.step(0.05)
        output.write(stepper)
        assert output.frames_written == 2
    with netCDF4.Dataset(out) as nc:
        assert nc["time"][:, 0].tolist() == pytest.approx([0.0, 0.02])
        assert nc["y"][1, :].tolist() == pytest.approx([0.02] * 4)
        assert nc.getncattr("resume_step") == 1
        assert nc.getncattr("rho0") == 1000.0


def test_a_frame_that_fails_its_check_is_not_written(tmp_path):
    def refuse(rho, stepper, frame):
        raise SimulationError("too dense", stepper.step_count, stepper.time)

    out = tmp_path / "run.nc"
    with Destination(out) as destination, \
            Output(destination, _table(), _spec(density_check=refuse)) as output:
        with pytest.raises(SimulationError):
            output.write(FakeStepper())
        output.write(FakeStepper(), check=False)  # the last good state, unchecked
        assert output.frames_written == 1


def test_tracers_seeded_later_join_a_provisional_history(tmp_path):
    out, stepper, table = tmp_path / "run.nc", FakeStepper(), _table()
    table.has_parent = True  # as tracer seeding sets it
    with Destination(out) as destination, \
            Output(destination, table, _spec(provisional=True)) as output:
        output.write(stepper)
        assert str(output.writer.path).endswith(".part")
        output.add_tracers(np.array([4, 5]), np.array([0, 1]))
        stepper.step(0.05)
        output.write(stepper)
    with netCDF4.Dataset(out) as nc:
        nc.set_auto_mask(False)
        assert nc.dimensions["trajectory"].size == 6
        assert nc["parent"][:].tolist() == [NO_PARENT] * 4 + [0, 1]
        x = nc["x"][:]
        assert np.isnan(x[:, 4:]).all() and np.isfinite(x[:, :4]).all()
        assert nc["time"][:, 0].tolist() == pytest.approx([0.0, 0.02])
    assert not list(tmp_path.glob("*.part"))
