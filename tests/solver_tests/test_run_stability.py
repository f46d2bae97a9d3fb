"""solver.run_stability: the density check that stops a run, the Mach warning."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from _run_fakes import fake_scene

from solver.integrator import SimulationError
from solver.run_stability import DensityCheck, mach_warning


def _stepper(scheme="paper"):
    return SimpleNamespace(time=0.25, vmax=3.0, step_count=40, scheme=scheme)


def test_compression_beyond_the_bound_stops_the_run():
    check = DensityCheck(fake_scene(c_s=10.0))
    check(np.array([1000.0, 1200.0]), _stepper(), 3)  # 0.2: within 0.25
    with pytest.raises(SimulationError, match=r"reached 0\.3 at t = 0\.25 s \(frame 4\)") as err:
        check(np.array([1000.0, 1300.0]), _stepper(), 4)
    assert "c_s = 10 m/s is too small" in str(err.value) and err.value.step == 40
    assert check.largest == pytest.approx(0.3)


def test_expansion_counts_only_where_the_scheme_carries_its_density():
    thin = np.array([700.0, 1000.0])
    DensityCheck(fake_scene(scheme="paper"))(thin, _stepper(), 1)  # a free surface: fine
    with pytest.raises(SimulationError, match=r"fell to 0\.7 .*scheme = \"delta\""):
        DensityCheck(fake_scene(scheme="delta"))(thin, _stepper("delta"), 1)


@pytest.mark.parametrize("bound", [0.0, math.inf])
def test_a_bound_of_0_or_inf_switches_the_check_off(bound):
    check = DensityCheck(fake_scene(max_density_deviation=bound))
    check(np.array([5000.0]), _stepper(), 0)
    assert check.largest == pytest.approx(4.0)


def test_mach_warning_above_a_tenth_of_the_sound_speed_only():
    assert mach_warning(10.0, SimpleNamespace(vmax=1.0005, time=0.0)) == ""  # round-off
    text = mach_warning(10.0, SimpleNamespace(vmax=2.0, time=0.5))
    assert text.startswith("|v|max = 2 m/s exceeds c_s / 10 = 1 m/s (Mach 0.2) at t = 0.5 s")
