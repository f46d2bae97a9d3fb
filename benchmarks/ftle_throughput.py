"""FTLE throughput: the double-gyre flow map and FTLE field, and a 3D field of 1M particles.

Run by hand (not a test)::

    python benchmarks/ftle_throughput.py                       # both cases, all threads
    python benchmarks/ftle_throughput.py --cases gyre --threads 2

Each case runs in its own process, so the peak memory printed is that case's own (peak
resident set size, minus the process's size after the imports and a warm-up run, so numba's
compilation and the interpreter are not counted). Every stage is run once to compile (or
load numba's cache) and then timed.

* ``gyre``: the 401 x 201 seeding of [0, 2] x [0, 1], T = 10, RK4 at dt = 0.05 (200 steps;
  ``flowstruct.lagrangian.analytic_flows.advect``, re-exported as
  ``flowstruct.lagrangian.ftle.advect``), then
  ``ftle_from_flow_map`` on the flattened seeds with the default 8 neighbours, and with the
  4 axis neighbours (the central difference).
* ``3d``: 1M particles (100^3, jittered lattice 0.2 dx, random storage order) and a smooth
  nonlinear flow map, through ``ftle_field`` on a two-frame history (26 nearest neighbours
  within the 2 h support).
* baselines, in the same run, as ratios: the same RK4 written as plain vectorised numpy
  (four velocity evaluations of all seeds per step), and the grid central-difference FTLE
  (``numpy.gradient`` + ``eigvalsh``, :func:`flowstruct.lagrangian.ftle.grid_ftle`). For scale, the
  issue quotes numbacs 0.2 at about 1.2 CPU-s for this flow map and under 20 ms for its
  FTLE; numbacs is not measured here (its numbalsoda dependency builds only with a
  Fortran compiler, which this machine lacks).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_gyre(threads):
    import numba
    import numpy as np

    from flowstruct.lagrangian import ftle as F

    numba.set_num_threads(threads)
    x = np.linspace(0, 2, 401)
    y = np.linspace(0, 1, 201)
    gx, gy = np.meshgrid(x, y)
    seeds = np.column_stack([gx.ravel(), gy.ravel()])
    flow = F.double_gyre()
    F.advect(flow, seeds[:10], 0.0, 10.0, dt=0.05)
    F.ftle_from_flow_map(seeds[:1000], seeds[:1000], 10.0)
    base = _rss_mb()
    cpu0, t0 = time.process_time(), time.perf_counter()
    x1 = F.advect(flow, seeds, 0.0, 10.0, dt=0.05)
    advect_s, advect_cpu = time.perf_counter() - t0, time.process_time() - cpu0
    cpu0, t0 = time.process_time(), time.perf_counter()
    x1_coarse = F.advect(flow, seeds, 0.0, 10.0, dt=0.1)
    coarse_s, coarse_cpu = time.perf_counter() - t0, time.process_time() - cpu0
    t0 = time.perf_counter()
    f8, valid, _ = F.ftle_from_flow_map(seeds, x1, 10.0)
    ftle8_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    F.ftle_from_flow_map(seeds, x1, 10.0, neighbours=4)
    ftle4_s = time.perf_counter() - t0
    # Baselines: the same RK4 in vectorised numpy, and the grid central-difference FTLE.
    def numpy_gyre(p, t, A=0.1, eps=0.25, om=2 * np.pi / 10):
        a = eps * np.sin(om * t)
        b = 1 - 2 * a
        f = a * p[:, 0] ** 2 + b * p[:, 0]
        u = -np.pi * A * np.sin(np.pi * f) * np.cos(np.pi * p[:, 1])
        v = np.pi * A * np.cos(np.pi * f) * np.sin(np.pi * p[:, 1]) * (2 * a * p[:, 0] + b)
        return np.column_stack([u, v])

    t0 = time.perf_counter()
    x1_np = F.advect(numpy_gyre, seeds, 0.0, 10.0, dt=0.05)
    numpy_advect_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    F.grid_ftle(x1.reshape(201, 401, 2), (x[1] - x[0], y[1] - y[0]), 10.0)
    grid_ftle_s = time.perf_counter() - t0
    return {"case": "gyre", "seeds": len(seeds), "threads": threads,
            "advect_s": advect_s, "advect_cpu_s": advect_cpu, "ftle_8nbr_s": ftle8_s,
            "ftle_4nbr_s": ftle4_s, "advect_dt0.1_s": coarse_s, "advect_dt0.1_cpu_s": coarse_cpu,
            "dt0.1_max_position_diff": float(np.abs(x1_coarse - x1).max()),
            "numpy_rk4_s": numpy_advect_s,
            "numpy_rk4_max_diff": float(np.abs(x1_np - x1).max()),
            "grid_ftle_s": grid_ftle_s, "max_ftle": float(np.nanmax(f8)),
            "valid": bool(valid.all()), "peak_mb_above_base": _rss_mb() - base}


def run_3d(threads, n_target=1_000_000):
    import numba
    import numpy as np

    import flowstruct
    from flowstruct.lagrangian import ftle as F
    from solver.core.kernels import smoothing_length

    numba.set_num_threads(threads)
    dx = 0.01
    m = round(n_target ** (1 / 3))
    axis = (np.arange(m) + 0.5) * dx
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    x0 = (grid + rng.uniform(-0.2, 0.2, grid.shape) * dx)[rng.permutation(len(grid))]
    del grid
    L = m * dx
    k = 2 * np.pi / L
    # A smooth volume-preserving-ish shear/strain map with FTLEs of order 1.
    x1 = x0.copy()
    x1[:, 0] += 0.05 * L * np.sin(k * x0[:, 1])
    x1[:, 1] += 0.05 * L * np.sin(k * x0[:, 2])
    x1[:, 2] += 0.05 * L * np.sin(k * x0[:, 0])
    n = len(x0)
    pos = np.stack([x0, x1])
    del x1
    ds = flowstruct.from_arrays(pos, np.zeros_like(pos), 1000 * dx ** 3,
                                np.full((2, n), 1000.0), smoothing_length(dx, 55, 3),
                                time=[0.0, 1.0])
    small = ds.isel(particle=slice(0, 2000))
    F.ftle_field(small, 0.0, 1.0)  # compile / load the cache
    base = _rss_mb()
    t0 = time.perf_counter()
    field = F.ftle_field(ds, 0.0, 1.0)
    field_s = time.perf_counter() - t0
    return {"case": "3d", "particles": n, "threads": threads, "ftle_field_s": field_s,
            "particles_per_s": n / field_s, "valid_fraction": float(field.ftle_valid.mean()),
            "median_ftle": float(np.nanmedian(field.values)),
            "peak_mb_above_base": _rss_mb() - base,
            "input_mb": pos.nbytes / 2 ** 20}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["gyre", "3d"], choices=["gyre", "3d"])
    parser.add_argument("--threads", type=int, default=os.cpu_count())
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        result = run_gyre(args.threads) if args.one == "gyre" else run_3d(args.threads,
                                                                          args.particles)
        print(json.dumps(result))
        return
    results = {}
    for case in args.cases:
        out = subprocess.run([sys.executable, __file__, "--one", case, "--threads",
                              str(args.threads), "--particles", str(args.particles)],
                             capture_output=True, text=True, check=True)
        results[case] = json.loads(out.stdout.strip().splitlines()[-1])
        print(json.dumps(results[case]))
    if "gyre" in results:
        g = results["gyre"]
        print(f"double gyre 401x201, T = 10, RK4 dt = 0.05: advection {g['advect_s']:.2f} s "
              f"wall / {g['advect_cpu_s']:.2f} s CPU (dt = 0.1: {g['advect_dt0.1_cpu_s']:.2f} s CPU; "
              f"plain numpy RK4 {g['numpy_rk4_s']:.2f} s: "
              f"ratio {g['numpy_rk4_s'] / g['advect_s']:.1f}x); FTLE {1e3 * g['ftle_8nbr_s']:.0f}"
              f" ms (8 neighbours), {1e3 * g['ftle_4nbr_s']:.0f} ms (4), grid central "
              f"differences {1e3 * g['grid_ftle_s']:.0f} ms (ratio "
              f"{g['ftle_8nbr_s'] / g['grid_ftle_s']:.1f}x); peak "
              f"{g['peak_mb_above_base']:.0f} MB")
    if "3d" in results:
        r = results["3d"]
        print(f"3D FTLE field, {r['particles']} particles: {r['ftle_field_s']:.2f} s "
              f"({r['particles_per_s']:.3g} particles/s), peak {r['peak_mb_above_base']:.0f} MB "
              f"above the {r['input_mb']:.0f} MB two-frame input")

if __name__ == "__main__":
    main()
