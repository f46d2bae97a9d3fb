"""Speed against accuracy on the 2D Taylor-Green vortices (Re = 100), by resolution.

Run by hand::

    python benchmarks/taylor_green_accuracy.py                  # nx = 25, 50, 100 to t = 1
    python benchmarks/taylor_green_accuracy.py --nx 50 --end-time 2 --shifting 0 10
    python benchmarks/taylor_green_accuracy.py --end-time 2 --scheme corrected paper delta

For each scheme (numerics.scheme), resolution and particle-shifting coefficient it prints
the error of the Taylor-Green mode amplitude against U exp(-8 pi^2 t / Re) (the maximum
over the output frames), the decay rate fitted over t >= 0.3 against 8 pi^2 / Re, PySPH's
two measures at the end time (pysph/examples/taylor_green.py, ``post_process``): the
max-speed error ``|max|v| / (U exp(-8 pi^2 t / Re)) - 1|`` and the L1 error of the speed,
``mean_a | |v_a| - |v_e(x_a)| | / mean_a |v_e(x_a)|`` with ``v_e`` the exact field at the
particles' positions, and the wall time, so the cost of each digit is visible.

Measured (2026-12-18, 2 threads on a shared 2-core machine), t = 2, max-speed / L1 errors,
wall seconds (load average; "-": not recorded with the errors):

    scheme     A   nx = 25                  nx = 50                   nx = 100
    corrected  10  1.6% / 2.1%    -         0.54% / 0.54%   -         0.19% / 0.18%   -
    paper      10  10.75% / 8.94%  3 (1.4)  6.81% / 7.91%  15 (1.4)  11.95% / 5.34%  228 (3.9)
    delta      10  41.83% / 49.36%  3 (3.9) 41.99% / 50.59% 167 (4.0) -
    delta      30  24.46% / 35.29%  400 (12)

(``--scheme corrected paper``.) The "corrected" scheme (kernel-gradient-corrected pressure
force and continuity, Taylor-corrected shifting; docs/method.md §1 "Schemes"), which
``taylor_green_2d`` declares, converges: from nx = 50 to 100 its errors fall 2.8x
(max-speed) and 3.0x (L1), order 1.5 and 1.6; the paper scheme does not converge on
either measure. PySPH 1.0b2's EDAC at nx = 50, for comparison: 1.75% max-speed, 2.0% L1;
the corrected scheme is below that already at nx = 50.
The "delta" scheme (continuity density + delta-SPH diffusion, delta = 0.1) as it stands
is far more dissipative here than the paper scheme and does not converge: not a default.
(Its wall time at nx = 50 is unexplained: the dam break costs 9 s against the paper's 7 s.)
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import numpy as np

import solver
from flowstruct import open_history


def mode_amplitude(ds):
    x, v = ds.position.values, ds.velocity.values
    k = 2 * math.pi
    phi = np.stack([-np.cos(k * x[..., 0]) * np.sin(k * x[..., 1]),
                    np.sin(k * x[..., 0]) * np.cos(k * x[..., 1])], axis=-1)
    return (v * phi).sum(axis=(1, 2)) / (phi * phi).sum(axis=(1, 2))


def speed_errors(ds, k):
    """PySPH's max-speed and L1 speed errors of frame ``k`` (module docstring)."""
    t = float(ds.time.values[k])
    x, v = ds.position.values[k], ds.velocity.values[k]
    decay = math.exp(-8 * math.pi**2 * t / 100.0)
    w = 2 * math.pi
    u_e = -decay * np.cos(w * x[:, 0]) * np.sin(w * x[:, 1])
    v_e = decay * np.sin(w * x[:, 0]) * np.cos(w * x[:, 1])
    speed, exact = np.linalg.norm(v, axis=-1), np.hypot(u_e, v_e)
    max_speed = abs(speed.max() / decay - 1)
    return max_speed, np.mean(np.abs(speed - exact)) / np.mean(exact)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nx", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument("--end-time", type=float, default=1.0)
    parser.add_argument("--shifting", type=float, nargs="+", default=[10.0])
    parser.add_argument("--scheme", nargs="+", default=["corrected"],
                        help="numerics.scheme values, each set explicitly (default: corrected, "
                             "the scene's)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    print(f"# Taylor-Green 2D, Re = 100, to t = {args.end_time:g}, {args.threads} threads, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'scheme':>6} {'nx':>5} {'A':>5} {'particles':>9} {'steps':>7} "
          f"{'amplitude err':>13} {'rate err':>9} {'max-speed err':>13} {'L1 err':>7} "
          f"{'wall s':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for scheme, shifting, nx in ((s, a, n) for s in args.scheme for a in args.shifting
                                 for n in args.nx):
            scene = solver.load_scene("taylor_green_2d", spacing=1.0 / nx,
                                      end_time=args.end_time, output_interval=0.1,
                                      **{"numerics.shifting": shifting,
                                         "numerics.scheme": scheme})
            out = os.path.join(tmp, f"tg_{scheme}_{shifting:g}_{nx}.nc")
            t0 = time.perf_counter()
            summary = solver.run(scene, out, progress=False, threads=args.threads)
            wall = time.perf_counter() - t0
            ds = open_history(out)
            t = ds.time.values
            exact = np.exp(-8 * math.pi**2 * t / 100.0)
            amp = mode_amplitude(ds)
            late = t >= 0.3 - 1e-9
            rate = -np.polyfit(t[late], np.log(amp[late]), 1)[0]
            max_speed, l1 = speed_errors(ds, -1)
            print(f"{scheme:>6} {nx:>5} {shifting:>5g} {summary.particles['total']:>9,} "
                  f"{summary.steps:>7,} {np.max(np.abs(amp / exact - 1)):>13.2%} "
                  f"{rate / (8 * math.pi**2 / 100) - 1:>+9.2%} "
                  f"{max_speed:>13.2%} {l1:>7.2%} {wall:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
