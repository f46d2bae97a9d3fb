"""CPU-GPU parity: the same tiny scenes stepped by both backends, compared.

Used by tests/solver_tests/test_cuda_backend.py (the CUDA side under the simulator, in a subprocess,
because ``NUMBA_ENABLE_CUDASIM`` must be set before numba is imported) and by
benchmarks/gpu_check.py (on a real device)::

    NUMBA_ENABLE_CUDASIM=1 PYTHONPATH=tests python -m cuda_tools.cuda_parity OUT.npz [CASE ...]

runs the named cases (default: all) on the CUDA backend and saves every result array as
``<case>/<field>`` in OUT.npz; :func:`run_case` with ``backend="cpu"`` gives the reference
and :func:`compare` the verdict.

Why the backends do not agree bitwise, and the tolerances (:data:`TOLERANCE`):

* Both use the same neighbour lists in the same order (the device sort is made stable), so
  sums run in the same order, but for the CPU's symmetric force pass, which visits each
  fluid pair once and adds it to both particles (a different order of the same terms:
  round-off, about 1e-16 relative per operation); and a real GPU contracts ``a * b + c`` into fused
  multiply-adds (one rounding instead of two) and takes ``sqrt``, ``pow`` and ``/`` from
  libdevice, whose last bit can differ from the CPU's libm. Those 1-ulp differences in a
  density enter the stiff Tait equation (``dp = c_s^2 drho``) and grow over the steps.
* Under the simulator, float32 arithmetic is NumPy's (float32 op float32 stays float32,
  Python floats are weak), while numba promotes float32 with float64 constants to float64:
  float32 results there differ by float32 rounding, about 1e-7 relative per operation.
* Atomics decide only the order of the cell sort, which is then sorted (deterministic), and
  reductions are maxima (order-free); so they cause no difference.

Tolerances are in units of the smoothing length (positions) and the sound speed
(velocities), a few steps into the run: float64 ``1e-9 h`` and ``1e-9 c_s`` (rounding of
1e-16 amplified by at most ~10^6 over a few steps of a stiff system); float32 ``1e-4 h`` and
``1e-4 c_s`` (float32 rounding of 6e-8 on the domain coordinates, which are up to ~30 h,
is already 2e-6 h, and accelerations from float32 densities differ by ~1e-3 of their size).
"""

from __future__ import annotations

import sys

import numpy as np

#: name -> (scene, overrides, steps). Tiny: the simulator runs every CUDA thread as a
#: Python thread (~1 ms each per launch).
CASES = {
    # Walls, gravity, artificial viscosity, XSPH, free surface clamp (2D).
    "dam_break_2d": ("dam_break_2d", {"spacing": 0.2, "wall.0.upper": [2.0, 2.4],
                                      "wall.0.layers": 1,
                                      "domain.lower": [-0.7, -0.7],
                                      "domain.upper": [2.7, 3.2]}, 2),
    # Periodic on both axes, laminar viscosity, particle shifting, no walls or gravity.
    # (8 x 8 particles; 16 neighbours keep three cells across the period.)
    "taylor_green_2d": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16}, 3),
    "taylor_green_2d_float32": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16,
                                                    "numerics.precision": "float32"}, 2),
    # Passive tracers and an inlet-kind particle appended after start-up (two batches:
    # the first grows the device arrays, the second fits in place).
    "taylor_green_2d_tracers": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16}, 2),
    # The "delta" scheme (continuity density, delta-SPH diffusion with its hydrostatic
    # part): with walls and gravity, and periodic with shifting.
    "dam_break_2d_delta": ("dam_break_2d", {"spacing": 0.2, "wall.0.upper": [2.0, 2.4],
                                            "wall.0.layers": 1,
                                            "domain.lower": [-0.7, -0.7],
                                            "domain.upper": [2.7, 3.2],
                                            "numerics.scheme": "delta"}, 2),
    "taylor_green_2d_delta": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16,
                                                  "numerics.scheme": "delta"}, 2),
    # The "corrected" scheme (kernel-gradient correction, Taylor-corrected shifting):
    # walls, gravity, a free surface (its symmetric fallback), and periodic with shifting.
    "dam_break_2d_corrected": ("dam_break_2d", {"spacing": 0.2, "wall.0.upper": [2.0, 2.4],
                                                "wall.0.layers": 1,
                                                "domain.lower": [-0.7, -0.7],
                                                "domain.upper": [2.7, 3.2],
                                                "numerics.scheme": "corrected"}, 2),
    "taylor_green_2d_corrected": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16,
                                                      "numerics.scheme": "corrected"}, 2),
    # A moving wall face (the lid) with laminar viscosity: the corrected scheme's no-slip
    # ghost velocity against the walls (pair_terms.wall_no_slip), no gravity.
    "lid_driven_cavity_corrected": ("lid_driven_cavity", {"spacing": 0.125, "neighbours": 16,
                                                          "wall.0.layers": 2}, 2),
    # 3D: walls on five faces, gravity.
    "still_water_3d": ("still_water_3d", {"spacing": 0.125, "neighbours": 55,
                                          "wall.0.layers": 1,
                                          "wall.0.upper": [0.5, 0.5, 0.375],
                                          "domain.lower": [-0.2, -0.2, -0.2],
                                          "domain.upper": [0.7, 0.7, 0.6]}, 2),
}

#: precision -> (position tolerance / h, velocity tolerance / c_s); see the module docstring.
TOLERANCE = {"float64": (1e-9, 1e-9), "float32": (1e-4, 1e-4)}


def load_case(name, spacing=None):
    import solver

    scene_name, overrides, steps = CASES[name]
    overrides = dict(overrides, end_time=10.0, output_interval=10.0)
    if spacing is not None:
        overrides["spacing"] = spacing
    return solver.load_scene(scene_name, overrides), steps


def _add_tracers_and_inlet(stepper):
    """Kinds 2 (tracer) and 3 (inlet, moving at a prescribed velocity) appended."""
    n = stepper.ids.size
    tracers = np.array([[0.25, 0.25], [0.5, 0.5], [0.73, 0.1], [0.05, 0.95]])
    stepper.add_particles(n + np.arange(2), tracers[:2], np.zeros((2, 2)), np.zeros(2),
                          np.full(2, 2))
    stepper.add_particles(n + 2 + np.arange(3), np.vstack([tracers[2:], [[0.6, 0.3]]]),
                          [[0.0, 0.0], [0.0, 0.0], [0.1, 0.05]], [0.0, 0.0, 10.0],
                          [2, 2, 3])


#: Cases that change the particle set after start-up (need Stepper.add_particles).
AFTER_START = {"taylor_green_2d_tracers": _add_tracers_and_inlet}


def run_case(name, backend="cpu", steps=None):
    """Step case ``name`` on ``backend``; returns its state in particle-id order."""
    from solver.geometry import build_particles
    from solver.runner import make_stepper

    scene, default_steps = load_case(name)
    stepper = make_stepper(scene, build_particles(scene), backend)
    stepper.initialise()
    if name in AFTER_START:
        AFTER_START[name](stepper)
    for _ in range(default_steps if steps is None else steps):
        stepper.step(scene.end_time)
    stepper.refresh_density()
    x, v, rho, p = stepper.frame()[-4:]  # (ids,) position, velocity, density, pressure
    return {"position": x, "velocity": v, "density": rho, "pressure": p,
            "time": np.float64(stepper.time), "steps": np.int64(stepper.step_count),
            "list_builds": np.int64(stepper.list_builds),
            "h": np.float64(stepper.kernel.h), "c_s": np.float64(scene.fluid.c_s),
            "precision": np.str_(scene.numerics.precision)}


def compare(cpu: dict, gpu: dict) -> dict:
    """Largest differences in units of h (positions) and c_s (velocities), and whether they
    are within :data:`TOLERANCE`; also the relative density difference."""
    h, c_s = float(cpu["h"]), float(cpu["c_s"])
    dx = float(np.max(np.abs(gpu["position"].astype(np.float64) - cpu["position"]))) / h
    dv = float(np.max(np.abs(gpu["velocity"].astype(np.float64) - cpu["velocity"]))) / c_s
    drho = float(np.max(np.abs(gpu["density"].astype(np.float64) - cpu["density"])
                        / cpu["density"]))
    tol_x, tol_v = TOLERANCE[str(cpu["precision"])]
    # The time step follows |v|max and |a|max, so it carries the same rounding.
    same_steps = int(cpu["steps"]) == int(gpu["steps"]) and \
        abs(float(cpu["time"]) - float(gpu["time"])) <= tol_v * float(cpu["time"])
    return {"position_error_h": dx, "velocity_error_cs": dv, "density_error_rel": drho,
            "tolerance_h": tol_x, "tolerance_cs": tol_v, "same_steps": same_steps,
            "ok": bool(dx <= tol_x and dv <= tol_v and same_steps)}


def save(path, results: dict) -> None:
    flat = {f"{case}/{key}": value for case, res in results.items() for key, value in
            res.items()}
    np.savez(path, **flat)


def load(path) -> dict:
    out: dict = {}
    with np.load(path) as data:
        for key in data.files:
            case, field = key.split("/", 1)
            out.setdefault(case, {})[field] = data[key]
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__)
        return 2
    out, names = argv[0], argv[1:] or list(CASES)
    save(out, {name: run_case(name, "cuda") for name in names})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
