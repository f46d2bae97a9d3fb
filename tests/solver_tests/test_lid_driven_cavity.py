"""The moving wall face (``[[wall]] moving``, ``velocity``) and the ``lid_driven_cavity``
scene: the lid's particles carry the lid velocity, and it drives the fluid next to it, on
the CPU and on the CUDA backend under numba's simulator (one subprocess, as in
test_cuda_backend.py; behind ``-m slow``, for its start-up); the centreline velocities
against Ghia et al. (1982) behind ``-m slow`` too (benchmarks/lid_driven_cavity.py runs
the full ladder)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import solver
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID
from solver.geometry import build_particles
from solver.runner import make_stepper
from solver.scene import SceneError

REPO = Path(__file__).resolve().parents[2]

#: 8 x 8 fluid particles, one wall layer: small enough for the simulator.
TINY = {"spacing": 0.125, "neighbours": 16, "wall.0.layers": 1, "end_time": 1.0,
        "output_interval": 1.0}
STEPS = 3


def test_the_scene_is_the_re_100_cavity():
    scene = solver.load_scene("lid_driven_cavity")
    wall = scene.walls[0]
    assert wall.faces == ("-x", "+x", "-y", "+y") and wall.moving == ("+y",)
    assert wall.velocity == (1.0, 0.0) and scene.fluid.viscosity == 0.01  # Re = U L / nu
    assert scene.numerics.scheme == "corrected" and scene.gravity is None


def test_the_lid_layers_and_top_corners_carry_the_lid_velocity():
    scene = solver.load_scene("lid_driven_cavity", spacing=0.1)
    parts = build_particles(scene)
    wall = parts.kind == KIND_BOUNDARY
    x, v = parts.position[wall], parts.velocity[wall]
    lid = x[:, 1] > 1.0
    # 3 layers across the 10 inner columns and the 3 + 3 corner columns
    assert lid.sum() == 3 * 16
    np.testing.assert_array_equal(v[lid], np.tile([1.0, 0.0], (lid.sum(), 1)))
    np.testing.assert_array_equal(v[~lid], 0.0)
    np.testing.assert_array_equal(parts.velocity[parts.kind == KIND_FLUID], 0.0)


@pytest.mark.parametrize("override, phrase", [
    ({"wall.0.velocity": [1.0, 0.5]}, "tangential"),
    ({"wall.0.faces": ["-x", "+x", "-y"]}, "is not a face of wall.0"),
    ({"wall.0.moving": ["+y", "+y"]}, "distinct faces"),
])
def test_a_lid_that_would_move_the_wall_or_is_no_face_is_refused(override, phrase):
    with pytest.raises(SceneError, match=phrase):
        solver.load_scene("lid_driven_cavity", override)


def test_a_velocity_without_moving_faces_is_refused():
    with pytest.raises(SceneError, match="moves no particle"):
        solver.load_scene("still_water_2d", {"wall.0.velocity": [1.0, 0.0]})


def step_cavity(backend, overrides=TINY, steps=STEPS):
    """(positions, velocities, kind) by particle id after ``steps`` steps."""
    scene = solver.load_scene("lid_driven_cavity", overrides)
    parts = build_particles(scene)
    stepper = make_stepper(scene, parts, backend)
    stepper.initialise()
    for _ in range(steps):
        stepper.step(scene.end_time)
    x, v = stepper.frame()[-4:-2]
    return x, v, parts.kind


def assert_lid_drives_the_top_row(x, v, kind):
    """The fluid's top row moves with the lid (+x); the rest of the box barely moves."""
    fluid = kind == KIND_FLUID
    top = fluid & (x[:, 1] > 1.0 - 0.125)
    assert np.all(v[top, 0] > 0.0)
    low = fluid & (x[:, 1] < 0.5)
    assert v[top, 0].mean() > 10.0 * np.abs(v[low, 0]).mean()
    np.testing.assert_array_equal(v[kind == KIND_BOUNDARY][x[kind == KIND_BOUNDARY, 1] > 1.0],
                                  np.tile([1.0, 0.0], (np.sum(
                                      (kind == KIND_BOUNDARY) & (x[:, 1] > 1.0)), 1)))


def test_the_lid_drives_the_fluid_on_the_cpu():
    x, v, kind = step_cavity("cpu")
    assert_lid_drives_the_top_row(x, v, kind)
    # the same box with the lid at rest stays at rest
    _, still, _ = step_cavity("cpu", dict(TINY, **{"wall.0.velocity": [0.0, 0.0]}))
    np.testing.assert_array_equal(still, 0.0)


def test_the_corrected_scheme_pulls_against_the_mirrored_ghost_velocity():
    """One step from rest: the lid's viscous pull on the top row is Morris's term against
    the ghost velocity ``2 U - v_a`` (pair_terms.wall_no_slip) in the corrected scheme,
    against the lid's own ``U`` in the paper's: twice as strong (to the 2% by which the
    paper's Morris regularisation, 0.01 h^2 against 1e-4 h^2, weakens the nearest pairs)."""
    pulls = {}
    for scheme in ("corrected", "paper"):
        x, v, kind = step_cavity("cpu", dict(TINY, **{"numerics.scheme": scheme,
                                                     "numerics.dt": 1e-4}), steps=1)
        # the middle columns of the top row: clear of the corners' pressure
        top = (kind == KIND_FLUID) & (x[:, 1] > 1.0 - 0.125) & (np.abs(x[:, 0] - 0.5) < 0.3)
        pulls[scheme] = v[top, 0].mean()
    assert 1.9 < pulls["corrected"] / pulls["paper"] < 2.1


@pytest.mark.slow
def test_the_lid_drives_the_fluid_under_the_cuda_simulator(tmp_path):
    """Slow: the simulator's start-up and initialisation alone take a minute or more on a
    loaded machine; folded into test_cuda_backend's one subprocess it would cost only its
    steps."""
    out = tmp_path / "lid.npz"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import numpy as np
        from test_lid_driven_cavity import step_cavity
        x, v, kind = step_cavity("cuda")
        np.savez({str(out)!r}, x=x, v=v, kind=kind)
    """)
    env = {**__import__("os").environ, "NUMBA_ENABLE_CUDASIM": "1",
           "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    gpu = np.load(out)
    assert_lid_drives_the_top_row(gpu["x"], gpu["v"], gpu["kind"])
    # the corrected scheme gathers on both backends: the same sums in the same order
    x, v, _ = step_cavity("cpu")
    np.testing.assert_allclose(gpu["v"], v, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(gpu["x"], x, rtol=0.0, atol=1e-12)


@pytest.mark.slow
def test_centreline_velocities_approach_ghia_at_re_100(tmp_path):
    """nx = 20 to t = 10: the ladder's coarsest rung (docs/validation.md, "Lid-driven
    cavity"; measured 5.7%): within 7% of U_lid of Ghia's Tables I and II everywhere inside."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import lid_driven_cavity as ldc
    from flowstruct import open_history

    ds = open_history(ldc.run_history(20, 100, 10.0, tmp_path, threads=2))
    points = ldc.centrelines(ds.isel(time=-1).load(), 100)
    assert max(points["u_err"], points["v_err"]) < 0.07
