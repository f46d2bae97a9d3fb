"""The pre-run memory check (solver.preflight, solver.memory_estimate): the estimate is an
upper bound of a run's measured peak memory, and a run that cannot fit is refused with the
key to change and the finest spacing that fits."""

import json
import math
import os
import subprocess
import sys

import pytest

import solver.preflight
from solver.core.kernels import SUPPORT
from solver.core.neighbours import VERLET_SKIN, make_grid
from solver.scene import SceneError, load_scene

#: A run in a subprocess of its own, so that its peak resident memory is its alone: the
#: child reports its own high-water mark (VmHWM). Not ``ru_maxrss``: Linux carries that
#: across exec, so a child forked from a large test process would report the parent's size.
CHILD = """
import json, sys
import solver
from solver.scene import load_scene
scene = load_scene(sys.argv[1], overrides=json.loads(sys.argv[2]))
solver.run(scene, sys.argv[3], progress=False, overwrite=True)
hwm = next(line for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print("VmHWM", int(hwm.split()[1]) * 1024)
"""


def peak_memory(name, overrides, out):
    """Peak resident memory [bytes] of a run of ``name`` (the child's own VmHWM)."""
    proc = subprocess.run([sys.executable, "-c", CHILD, name, json.dumps(overrides),
                           str(out)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"the run of {name} {overrides} failed: {proc.stderr}"
    line = next(x for x in proc.stdout.splitlines() if x.startswith("VmHWM "))
    return int(line.split()[1])


def few_steps(name, spacing):
    """Overrides for a run of a few stable steps (every array exists after the first)."""
    scene = load_scene(name, overrides={"spacing": spacing})
    interval = 4 * scene.numerics.cfl * scene.smoothing_length / scene.fluid.c_s
    return {"spacing": spacing, "end_time": interval, "output_interval": interval}


@pytest.mark.parametrize("name,spacing", [("dam_break_2d", 0.01), ("dam_break_3d", 0.05)])
def test_the_estimate_is_above_the_measured_peak(name, spacing, tmp_path):
    # 23k and 70k particles: a few seconds each. The peak includes the interpreter, numba
    # and netCDF (the estimate's baseline) and every array of the first steps.
    overrides = few_steps(name, spacing)
    peak = peak_memory(name, overrides, tmp_path / "o.nc")
    estimate = solver.preflight.estimate(load_scene(name, overrides=overrides)).memory_bytes
    assert estimate >= peak, f"estimate {estimate / 1e6:.0f} MB < peak {peak / 1e6:.0f} MB"


def test_the_cells_bound_the_grid_of_the_search():
    # The old estimate counted cells one search radius wide; the grid's are half that.
    scene = load_scene("dam_break_3d", overrides={"spacing": 0.05})
    dom = scene.domain
    grid = make_grid(dom.lower, dom.upper, dom.periodic,
                     (SUPPORT + VERLET_SKIN) * scene.smoothing_length)
    cells = solver.preflight.estimate(scene).cells
    assert grid.total_cells <= cells <= 1.2 * grid.total_cells


def test_a_run_too_large_is_refused_with_a_spacing_that_fits(monkeypatch):
    available = 2.0 * 2**30
    monkeypatch.setattr(solver.preflight, "_available_memory", lambda: available)
    scene = load_scene("dam_break_3d", overrides={"spacing": 0.01})
    with pytest.raises(SceneError) as err:
        solver.preflight.check_size(scene)
    message = str(err.value)
    assert message.startswith("dam_break_3d.toml: 'spacing': 0.01 gives about")
    fits = float(message.rsplit("--set spacing=", 1)[1].rstrip(")"))
    assert 0.01 < fits < 0.05
    solver.preflight.check_size(load_scene("dam_break_3d", overrides={"spacing": fits}))
    # the finest at 3 significant digits: one step finer does not fit
    finer = round(fits - 10.0 ** (math.floor(math.log10(fits)) - 2), 12)
    with pytest.raises(SceneError, match="'spacing'"):
        solver.preflight.check_size(load_scene("dam_break_3d", overrides={"spacing": finer}))


def test_no_spacing_fits_below_the_baseline(monkeypatch):
    monkeypatch.setattr(solver.preflight, "_available_memory", lambda: 2.0**20)
    with pytest.raises(SceneError, match="'spacing': .* no spacing fits"):
        solver.preflight.check_size(load_scene("dam_break_2d"))


def test_available_memory_is_memavailable():
    available = solver.preflight._available_memory()
    physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert 0 < available <= physical


def test_a_periodic_scene_is_offered_a_spacing_that_divides_its_period(monkeypatch):
    # Taylor-Green's block fills its periodic unit box: the spacing must be 1/n there.
    monkeypatch.setattr(solver.preflight, "_available_memory", lambda: 2.0**30)
    with pytest.raises(SceneError, match="'spacing': 0.0005 gives about") as err:
        solver.preflight.check_size(load_scene("taylor_green_2d", overrides={"spacing": 5e-4}))
    fits = float(str(err.value).rsplit("--set spacing=", 1)[1].rstrip(")"))
    assert abs(1.0 / fits - round(1.0 / fits)) < 1e-9
    solver.preflight.check_size(load_scene("taylor_green_2d", overrides={"spacing": fits}))
