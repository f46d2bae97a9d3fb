"""GPU check: CPU-GPU parity on the real device, then 3D dam-break throughput at ~1M and ~5M.

One prepared script for a machine with an NVIDIA GPU (under five minutes on an H100)::

    pip install -e ".[cuda]"            # numba-cuda: the CUDA target
    python benchmarks/gpu_check.py      # parity + 1M and 5M particles, float64 and float32
    python benchmarks/gpu_check.py --sizes 1e6 --steps 20 --precision float32
    python benchmarks/gpu_check.py --neighbours 268   # DualSPHysics' neighbour count
    python benchmarks/gpu_check.py --json gpu_check.json   # figures for the record

1. **Parity**: every case of :mod:`cuda_tools.cuda_parity` (tests/cuda_tools/) (2D dam break with walls,
   periodic Taylor-Green in float64 and float32, tracers and an inlet-kind particle, 3D
   still water) stepped by both backends; positions and velocities must agree within
   ``cuda_parity.TOLERANCE`` (1e-9 h and 1e-9 c_s in float64: not bitwise, because the GPU
   fuses multiply-adds and its libdevice rounds sqrt/pow differently in the last bit). The
   script exits with status 1 if any case fails.
2. **Throughput**: the 3D dam break (``dam_break_3d``) with the spacing chosen for about
   1M and 5M particles in total (fluid ``2/dx^3`` plus three wall layers ``~123/dx^2``),
   a few warm-up steps (CUDA compilation), then ``--steps`` timed steps. Printed:
   particle-steps/s (all particles, as ``solver.run`` counts them); pair interactions/s,
   counting what the kernels evaluate: the neighbour pairs within the kernel support of
   every fluid particle (self excluded, from the device's own list) times four per step
   (density and force passes, two evaluations per step); and the DualSPHysics-style
   figure ``particle-steps/s x neighbours per particle`` with its ratio to the
   DualSPHysics 5.4 H100 figure of 9e10 (3.4e8 particle-steps/s x 268 neighbours);
   device memory in use after start-up (``current_context().get_memory_info()``). The CPU
   backend runs a few steps of the smallest size on the same machine for a GPU/CPU ratio.

``--tiny`` runs the same code at toy size (one parity case, the 3D parity scene as the
"benchmark") so that it can be tested under the CUDA simulator::

    NUMBA_ENABLE_CUDASIM=1 python benchmarks/gpu_check.py --tiny
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

# The parity cases live with the tests (tests/cuda_tools), not in the installed package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

#: DualSPHysics 5.4, 3D dam break on an H100 (issue 6): particle-steps/s and neighbours.
DUALSPHYSICS_PARTICLE_STEPS = 3.4e8
DUALSPHYSICS_NEIGHBOURS = 268
DUALSPHYSICS_PAIRS = DUALSPHYSICS_PARTICLE_STEPS * DUALSPHYSICS_NEIGHBOURS  # ~9.1e10

#: Issue 6's target on an H100.
TARGET_PAIRS = 1e11


def spacing_for(total: float) -> float:
    """dam_break_3d's spacing for about ``total`` particles: fluid ``2/dx^3`` (the
    1 x 1 x 2 m column) plus wall particles ``~123/dx^2`` (41 m^2 of tank, 3 layers),
    solved by bisection."""
    lo, hi = 1e-4, 1.0
    for _ in range(100):
        dx = math.sqrt(lo * hi)
        if 2.0 / dx**3 + 123.0 / dx**2 > total:
            lo = dx
        else:
            hi = dx
    return math.sqrt(lo * hi)


def parity(names, steps=None) -> bool:
    from cuda_tools import cuda_parity

    ok = True
    print("== parity: CUDA backend vs CPU backend ==")
    for name in names:
        t0 = time.perf_counter()
        cpu = cuda_parity.run_case(name, "cpu", steps)
        gpu = cuda_parity.run_case(name, "cuda", steps)
        v = cuda_parity.compare(cpu, gpu)
        ok &= v["ok"]
        print(f"  {name:26s} {'ok  ' if v['ok'] else 'FAIL'} "
              f"|dx|max = {v['position_error_h']:.2e} h (tol {v['tolerance_h']:.0e}), "
              f"|dv|max = {v['velocity_error_cs']:.2e} c_s (tol {v['tolerance_cs']:.0e}), "
              f"|drho/rho|max = {v['density_error_rel']:.2e}, same steps: {v['same_steps']}"
              f"  [{time.perf_counter() - t0:.1f} s]")
    print(f"  parity {'passed' if ok else 'FAILED'}")
    return ok


def _memory_used(cuda):
    from solver.core.cuda_target import simulator_enabled

    if simulator_enabled():
        return None
    import gc

    gc.collect()  # free the previous run's arrays first (numba defers deallocation)
    context = cuda.current_context()
    context.deallocations.clear()
    free, total = context.get_memory_info()
    return total - free, total


_PARTICLES: dict = {}


def _particles(scene):
    """The scene's particles, built once per spacing (both precisions use them)."""
    from solver.geometry import build_particles

    key = (scene.source, scene.spacing, scene.neighbours)
    if key not in _PARTICLES:
        _PARTICLES.clear()
        _PARTICLES[key] = build_particles(scene)
    return _PARTICLES[key]


def throughput(scene, steps, warmup, backend="cuda"):
    """Time ``steps`` steps after ``warmup``; returns a dict of figures."""
    from numba import cuda

    from solver.runner import make_stepper

    t0 = time.perf_counter()
    particles = _particles(scene)
    build_s = time.perf_counter() - t0
    mem0 = _memory_used(cuda) if backend == "cuda" else None
    stepper = make_stepper(scene, particles, backend)
    t0 = time.perf_counter()
    stepper.initialise()
    for _ in range(warmup):
        stepper.step(scene.end_time)
    if backend == "cuda":
        cuda.synchronize()
    setup_s = time.perf_counter() - t0
    mem1 = _memory_used(cuda) if backend == "cuda" else None
    stepper.timers.reset()
    builds0 = stepper.list_builds
    t0 = time.perf_counter()
    for _ in range(steps):
        stepper.step(scene.end_time)
    if backend == "cuda":
        cuda.synchronize()
    seconds = time.perf_counter() - t0
    n = int(stepper.ids.size)
    kind = stepper.kind
    n_fluid = int(np.sum(kind == 0))
    if backend == "cuda":
        pairs = stepper.pair_count()
    else:
        from solver.core.neighbours import neighbour_list

        *_, count, _ = neighbour_list(stepper.position, stepper.kind, stepper.grid,
                                      stepper.kernel.support)
        pairs = int(np.sum(count[kind == 0]))
    out = {
        "particles": n, "fluid": n_fluid, "steps": steps, "seconds": seconds,
        "build_s": build_s, "setup_s": setup_s,
        "particle_steps_per_s": n * steps / seconds,
        "neighbours_per_fluid": pairs / max(n_fluid, 1),
        "pairs_per_s": 4.0 * pairs * steps / seconds,
        "list_builds": stepper.list_builds - builds0,
        "stages": dict(stepper.timers.seconds),
    }
    out["dsph_style_pairs_per_s"] = out["particle_steps_per_s"] * out["neighbours_per_fluid"]
    if mem1 is not None:
        out["memory_used"] = mem1[0] - mem0[0]
        out["memory_total"] = mem1[1]
        out["memory_in_use"] = mem1[0]
    del stepper
    return out


def report(label, r):
    print(f"  {label}: {r['particles']:,} particles ({r['fluid']:,} fluid), "
          f"{r['neighbours_per_fluid']:.1f} neighbours per fluid particle")
    print(f"    {r['steps']} steps in {r['seconds']:.3f} s "
          f"(build {r['build_s']:.1f} s, start-up + warm-up {r['setup_s']:.1f} s, "
          f"{r['list_builds']} list builds)")
    print(f"    particle-steps/s        {r['particle_steps_per_s']:.3e}")
    print(f"    pair interactions/s     {r['pairs_per_s']:.3e}  (density + force passes, "
          f"2 evaluations per step; target {TARGET_PAIRS:.0e}: "
          f"{r['pairs_per_s'] / TARGET_PAIRS:.2f}x)")
    print(f"    DualSPHysics-style      {r['dsph_style_pairs_per_s']:.3e}  (particle-steps/s x "
          f"neighbours) = {r['dsph_style_pairs_per_s'] / DUALSPHYSICS_PAIRS:.3f}x DualSPHysics "
          f"5.4 on an H100 ({DUALSPHYSICS_PAIRS:.2e})")
    if "memory_used" in r:
        print(f"    device memory           {r['memory_used'] / 2**30:.2f} GiB for this run, "
              f"{r['memory_in_use'] / 2**30:.2f} of {r['memory_total'] / 2**30:.1f} GiB in use")
    total = sum(r["stages"].values()) or 1.0
    print("    step share              " + ", ".join(
        f"{k} {100 * v / total:.0f}%" for k, v in r["stages"].items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e6, 5e6],
                    help="total particle counts of the dam break (default 1e6 5e6)")
    ap.add_argument("--steps", type=int, default=50, help="timed steps per size")
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps first")
    ap.add_argument("--precision", nargs="+", default=["float64", "float32"],
                    choices=["float64", "float32"])
    ap.add_argument("--neighbours", type=float, default=None,
                    help="target neighbours per particle (default: the scene's 55)")
    ap.add_argument("--cpu-steps", type=int, default=3,
                    help="CPU backend steps at the smallest size, for a ratio (0: skip)")
    ap.add_argument("--skip-parity", action="store_true")
    ap.add_argument("--json", metavar="FILE", help="also write every figure as JSON")
    ap.add_argument("--tiny", action="store_true",
                    help="toy sizes, for the CUDA simulator (tests)")
    args = ap.parse_args(argv)

    from cuda_tools import cuda_parity

    import solver
    from solver.core.cuda_target import require_cuda, simulator_enabled

    cuda = require_cuda()
    if simulator_enabled():
        device = "CUDA simulator"
    else:
        device = cuda.get_current_device().name
        device = device.decode() if isinstance(device, bytes) else device
    print(f"device: {device}; numba {__import__('numba').__version__}, "
          f"numba.cuda {getattr(cuda, 'implementation', 'numba-cuda')}")

    ok = True
    if not args.skip_parity:
        names = ["taylor_green_2d"] if args.tiny else list(cuda_parity.CASES)
        ok = parity(names, steps=1 if args.tiny else None)

    print("== throughput: 3D dam break ==")
    if args.tiny:
        scenes = [("tiny 3D (still_water_3d parity scene), float64",
                   cuda_parity.load_case("still_water_3d")[0])]
        steps, warmup, cpu_steps = 1, 1, 1
    else:
        scenes = []
        for size in args.sizes:
            for precision in args.precision:
                overrides = {"spacing": spacing_for(size), "end_time": 100.0,
                             "output_interval": 100.0, "numerics.precision": precision}
                if args.neighbours is not None:
                    overrides["neighbours"] = args.neighbours
                scenes.append((f"~{size:.0e} particles, {precision}",
                               solver.load_scene("dam_break_3d", overrides)))
        steps, warmup, cpu_steps = args.steps, args.warmup, args.cpu_steps
    first = None
    results = {"device": device, "parity_ok": bool(ok), "runs": {}}
    for label, scene in scenes:
        r = throughput(scene, steps, warmup)
        report(f"CUDA, {label}, dx = {scene.spacing:.4g} m", r)
        results["runs"][f"cuda {label}"] = r
        if first is None:
            first = (label, scene, r)
    if cpu_steps > 0 and first is not None:
        label, scene, r_gpu = first
        r_cpu = throughput(scene, cpu_steps, 1, backend="cpu")
        report(f"CPU backend ({__import__('numba').get_num_threads()} threads), {label}", r_cpu)
        results["runs"][f"cpu {label}"] = r_cpu
        print(f"  GPU / CPU particle-steps/s: "
              f"{r_gpu['particle_steps_per_s'] / r_cpu['particle_steps_per_s']:.1f}x")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"host peak memory {peak:.2f} GiB")
    if args.json:
        results["host_peak_gib"] = peak
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    if not ok:
        print("parity FAILED: see above", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
