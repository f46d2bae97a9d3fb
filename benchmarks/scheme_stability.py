"""Each scheme at the extremes of its parameters: runs stably, or stops with a clear message.

Run by hand (not a test)::

    python benchmarks/scheme_stability.py                        # the whole sweep
    python benchmarks/scheme_stability.py --schemes corrected --end-time 0.2 --nx 25 50

For each ``numerics.scheme`` it runs the Taylor-Green scene (Re = 100, U = 1) and the 2D dam
break over a short time at the extremes issue 14 names:

- the sound speed ``c_s`` = 10 and 20 U (``fluid.c_s``; Taylor-Green only, the dam break's
  ``c_s`` is set from its height);
- the time-step factor ``numerics.cfl`` from 0.1 up to 1 (the largest the scene accepts),
  to find where each scheme stops being stable; with ``--with-force-factor`` the force
  factor ``numerics.force_factor`` takes the same value (both limits scaled together, as
  benchmarks/speed_accuracy_timestep.py scales them);
- float32 storage (``numerics.precision``);
- resolutions from nx = 25 to 200 (Taylor-Green; ``--nx``).

A run is **stable** when it reaches the end time with finite fields (its Taylor-Green
max-speed error against the exact decay is printed), and **stopped** when the solver raises
its own error (``SimulationError``: non-finite values, escaped particles, a density
deviation past ``numerics.max_density_deviation``, a CFL violation): the message is printed,
so the table shows which limit each setting hit. Any other exception is a bug and is
printed as such (**crashed**).

Measured (2026-12-24, 2 threads, load ~1.5-2; the defaults, and ``--end-time 0.8 --nx 25``):
no run crashed. At t = 0.2 every scheme is stable at nx = 25 to 200, at c_s = 10 and 20 U,
at every time-step factor and in float32, except the paper scheme's Taylor-Green at
cfl = 1 (density guard). To t = 0.8: the paper scheme's Taylor-Green stops at cfl 0.75 and
1 (rho/rho0 - 1 = 0.90 and 0.76); the dam break (a/20, past the far-wall impact) runs at
every factor and in float32 under paper and delta (at alpha 0.1, and again at the scenes'
alpha = 0.01: ``--schemes paper delta --end-time 0.8 --nx 25``, load 1.4); the corrected
scheme's stops at cfl 0.1, 0.25, 0.75 (its density falls to 0.45, 0.05, 0.34 rho0) and 1
and in float32 (a particle leaves the domain at t = 0.77 s), and runs at 0.5. The README's table has the errors.

Again with the defaults of issue 29 (cfl = force_factor = 0.5; 2026-12-25, ``--nx 25 --cfl
0.5 0.75 1 --with-force-factor --end-time 0.8 --threads 1``, load 12-20): no run crashed.
Paper: Taylor-Green stable at 0.5 (and at c_s = 10 and 20 U, and in float32), stopped at
0.75 and 1 (density guard at t = 0.2: rho/rho0 - 1 = 0.39 and 1.19); the dam break stable
at every factor and in float32. Delta: stable everywhere, both cases. Corrected:
Taylor-Green stable at every factor (max-speed error 0.55% / 0.26% / 2.4% at 0.5 / 0.75 /
1); its dam break stops at t = 0.6 s at every factor (density 0.20-0.22 rho0 after the
far-wall impact, as the 2D ladder's a/dx 20 runs stop at every factor from 0.25 up:
docs/method.md §1, "Time step"; the dam-break scenes take the paper scheme). So 0.5 keeps
a margin of 1.5x below the first factor that stops a stable scheme.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
import warnings

import numpy as np

import solver
from solver.integrator import SimulationError


def taylor_green_error(path):
    """PySPH's max-speed error ``|max|v| / exp(-8 pi^2 t / Re) - 1|`` at the last frame."""
    from flowstruct import open_history

    ds = open_history(path)
    t = float(ds.time.values[-1])
    speed = np.linalg.norm(ds.velocity.values[-1], axis=-1).max()
    return abs(speed / math.exp(-8 * math.pi**2 * t / 100.0) - 1)


def settings(args):
    """``(case, scene name, overrides)`` of every run of the sweep."""
    runs = []
    for scheme in args.schemes:
        base = {"numerics.scheme": scheme}
        for nx in args.nx:
            runs.append(("taylor_green", "taylor_green_2d",
                         dict(base, spacing=1.0 / nx)))
        for c_s in (10.0, 20.0):
            runs.append(("taylor_green", "taylor_green_2d",
                         dict(base, spacing=1 / 25, **{"fluid.c_s": c_s})))
        for cfl in args.cfl:
            factors = {"numerics.cfl": cfl}
            if args.with_force_factor:
                factors["numerics.force_factor"] = cfl
            runs.append(("taylor_green", "taylor_green_2d",
                         dict(base, spacing=1 / 25, **factors)))
            runs.append(("dam_break", "dam_break_2d",
                         dict(base, spacing=0.05, **factors)))
        runs.append(("taylor_green", "taylor_green_2d",
                     dict(base, spacing=1 / 25, **{"numerics.precision": "float32"})))
        runs.append(("dam_break", "dam_break_2d",
                     dict(base, spacing=0.05, **{"numerics.precision": "float32"})))
    return runs


def one_run(case, name, overrides, args, workdir):
    scene = solver.load_scene(name, end_time=args.end_time,
                              output_interval=args.end_time / 4, **overrides)
    out = os.path.join(workdir, "run.nc")
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solver.run(scene, out, progress=False, threads=args.threads, overwrite=True)
    except SimulationError as err:
        return "stopped", str(err).split(":")[0], time.perf_counter() - t0
    except Exception as err:  # noqa: BLE001 - a crash is what this sweep looks for
        return "crashed", f"{type(err).__name__}: {err}", time.perf_counter() - t0
    wall = time.perf_counter() - t0
    detail = f"max-speed error {taylor_green_error(out):.2%}" if case == "taylor_green" else ""
    return "stable", detail, wall


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta", "corrected"])
    parser.add_argument("--nx", type=int, nargs="+", default=[25, 50, 100, 200])
    parser.add_argument("--cfl", type=float, nargs="+", default=[0.1, 0.25, 0.5, 0.75, 1.0])
    parser.add_argument("--with-force-factor", action="store_true",
                        help="set numerics.force_factor to each --cfl value as well")
    parser.add_argument("--end-time", type=float, default=0.2)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    print(f"# scheme stability to t = {args.end_time:g} s, {args.threads} threads, "
          f"load average {os.getloadavg()[0]:.2f}")
    print("| case | settings | outcome | detail | wall s |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as workdir:
        for case, name, overrides in settings(args):
            outcome, detail, wall = one_run(case, name, overrides, args, workdir)
            shown = ", ".join(f"{k.split('.')[-1]}={v:.4g}" if isinstance(v, float)
                              else f"{k.split('.')[-1]}={v}" for k, v in overrides.items())
            print(f"| {case} | {shown} | {outcome} | {detail} | {wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()
