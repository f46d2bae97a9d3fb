"""LAVD on the double gyre: flowstruct against numbacs 0.2.0 on the same trajectories.

Seeds on a cell-centred grid of [0, 2] x [0, 1] are advected with :func:`flowstruct.advect`
(RK4, dt 0.05) and stored every ``T / frames`` as a particle history. Three LAVD fields
(Haller et al. 2016) of the same trajectories:

1. ``flowstruct.lavd``: vorticity from the particles' corrected SPH VGT, volume-weighted
   mean, trapezoid in time: what the toolkit does with an SPH history;
2. the same trapezoid with the exact double-gyre vorticity (isolates the VGT's error);
3. numbacs' ``lavd_grid_2D`` with the exact vorticity (its mean over the grid, composite
   Simpson in time), run in the numbacs venv (``bash benchmarks/baselines/numbacs_setup.sh``).

Then the eddies: :func:`flowstruct.lavd_eddies` on field 1 and numbacs' ``rotcohvrt`` on
field 3 (convex-hull deficiency 0.01 for both), centres and areas side by side.

    python benchmarks/lavd_numbacs.py --numbacs .baselines/numbacs-venv/bin/python

Measured (201 x 101 seeds, T = 10, 101 frames, 2 shared cores at load ~7): the exact-
vorticity trapezoid and numbacs agree to 4.4e-4 of the maximum (the quadrature rule, Simpson
against trapezoid); flowstruct's SPH field differs from numbacs' by a median 8.5e-4, 99th
percentile 3.8e-2 of the maximum (correlation 0.99946), the VGT's error where the seeds
have been stretched into filaments, as against the exact-vorticity trapezoid. The eddies:
flowstruct (0.751, 0.736), area 0.258 and (1.502, 0.373), 0.281; numbacs' rotcohvrt lists
each LAVD maximum at least r = 0.2 apart with a curve, nine in all, five in the right gyre,
four in the left, the main ones at (0.751, 0.738), area 0.266 and (1.498, 0.371), 0.295.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import flowstruct

A, EPSILON, OMEGA = 0.1, 0.25, 2.0 * np.pi / 10.0


def exact_vorticity(x, t):
    """omega = laplacian of psi = A sin(pi f) sin(pi y): pi A sin(pi y) (2 a cos(pi f) -
    pi sin(pi f) (f'^2 + 1)), f = a x^2 + (1 - 2a) x, a = epsilon sin(omega t)."""
    a = EPSILON * np.sin(OMEGA * t)
    f = a * x[..., 0] ** 2 + (1 - 2 * a) * x[..., 0]
    df = 2 * a * x[..., 0] + 1 - 2 * a
    return np.pi * A * np.sin(np.pi * x[..., 1]) * (
        2 * a * np.cos(np.pi * f) - np.pi * np.sin(np.pi * f) * (df ** 2 + 1))


def history(nx, ny, T, frames):
    flow = flowstruct.double_gyre(A, EPSILON, OMEGA)
    dx, dy = 2.0 / nx, 1.0 / ny
    gx, gy = (np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dy
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1)
    times = np.linspace(0.0, T, frames)
    positions = [x]
    for k in range(frames - 1):
        x = flowstruct.advect(flow, x, times[k], times[k + 1] - times[k], dt=0.05)
        positions.append(x)
    positions = np.array(positions)
    velocity = np.array([flow(p, t) for p, t in zip(positions, times)])
    ds = flowstruct.from_arrays(positions, velocity, 1000.0 * dx * dy,
                                np.full(positions.shape[:2], 1000.0), 1.3 * dx, time=times,
                                spacing=dx)
    return ds, gx, gy, positions, times


NUMBACS = r"""
import json, sys, time
import numpy as np
from numba import njit
from numbacs.diagnostics import lavd_grid_2D
from numbacs.extraction import rotcohvrt
A, EPS, OM = 0.1, 0.25, 2.0 * np.pi / 10.0

@njit
def vort(pts):
    out = np.empty(pts.shape[0])
    for k in range(pts.shape[0]):
        t, x, y = pts[k, 0], pts[k, 1], pts[k, 2]
        a = EPS * np.sin(OM * t)
        f = a * x * x + (1 - 2 * a) * x
        df = 2 * a * x + 1 - 2 * a
        out[k] = np.pi * A * np.sin(np.pi * y) * (
            2 * a * np.cos(np.pi * f) - np.pi * np.sin(np.pi * f) * (df * df + 1))
    return out

d = np.load(sys.argv[1])
x, y, tspan, fm = d["x"], d["y"], d["tspan"], d["flowmap"]
X, Y = np.meshgrid(x, y, indexing="ij")
t = time.perf_counter()
lavd = lavd_grid_2D(fm, tspan, float(tspan[-1] - tspan[0]), vort, X.ravel(), Y.ravel())
elapsed = time.perf_counter() - t
rcv = rotcohvrt(lavd, x, y, r=0.2, convexity_deficiency=0.01, nlevs=100)
np.save(sys.argv[2], lavd)
out = []
for curve, centre in rcv:
    curve = np.asarray(curve)
    area = 0.5 * abs(np.dot(curve[:, 0], np.roll(curve[:, 1], -1))
                     - np.dot(curve[:, 1], np.roll(curve[:, 0], -1)))
    out.append({"centre": [float(c) for c in centre], "area": float(area)})
print(json.dumps({"seconds": elapsed, "eddies": out}))
"""


def run_numbacs(python, gx, gy, positions, times):
    nx, ny = gx.size, gy.size
    flowmap = np.ascontiguousarray(positions.transpose(1, 0, 2).reshape(nx, ny, -1, 2))
    with tempfile.TemporaryDirectory() as tmp:
        data, result, script = (os.path.join(tmp, n) for n in ("in.npz", "lavd.npy", "n.py"))
        np.savez(data, x=gx, y=gy, tspan=times, flowmap=flowmap)
        with open(script, "w") as f:
            f.write(NUMBACS)
        done = subprocess.run([python, script, data, result], capture_output=True,
                              text=True, check=True)
        return np.load(result), json.loads(done.stdout.strip().splitlines()[-1])


def compare(name, ours, reference):
    rel = np.abs(ours - reference) / np.abs(reference).max()
    corr = np.corrcoef(ours.ravel(), reference.ravel())[0, 1]
    print(f"{name}: |difference| / max: median {np.median(rel):.2e}, 99th pct "
          f"{np.percentile(rel, 99):.2e}, max {rel.max():.2e}; correlation {corr:.6f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--numbacs", help="python of the numbacs venv")
    parser.add_argument("--grid", type=int, nargs=2, default=(201, 101))
    parser.add_argument("--T", type=float, default=10.0)
    parser.add_argument("--frames", type=int, default=101, help="odd: Simpson in numbacs")
    args = parser.parse_args()
    print(f"load average: {os.getloadavg()}")
    ds, gx, gy, positions, times = history(*args.grid, args.T, args.frames)
    t = time.perf_counter()
    field = flowstruct.lavd(ds, 0.0, args.T)
    ours = field.values.reshape(gx.size, gy.size)
    print(f"flowstruct.lavd (SPH VGT on {ds.sizes['particle']} seeds, {args.frames} frames): "
          f"{time.perf_counter() - t:.2f} s")
    deviation = np.abs(exact_vorticity(positions, times[:, None])
                       - exact_vorticity(positions, times[:, None]).mean(axis=1, keepdims=True))
    exact = np.trapezoid(deviation, times, axis=0).reshape(gx.size, gy.size)
    eddies = flowstruct.lavd_eddies(ds, field, deficiency=0.01)
    for k in range(eddies.sizes["eddy"]):
        print(f"flowstruct eddy {k}: centre {np.round(eddies.centre.values[k], 3)}, area "
              f"{float(eddies.area[k]):.4f}, LAVD level {float(eddies.level[k]):.3f}")
    compare("flowstruct (SPH VGT) vs exact-vorticity trapezoid", ours, exact)
    if not args.numbacs:
        print("numbacs: not run (give --numbacs PYTHON)")
        return
    reference, info = run_numbacs(args.numbacs, gx, gy, positions, times)
    print(f"numbacs lavd_grid_2D: {info['seconds']:.2f} s (incl. its compilation)")
    for k, e in enumerate(info["eddies"]):
        print(f"numbacs eddy {k}: centre {np.round(e['centre'], 3)}, area {e['area']:.4f}")
    compare("exact-vorticity trapezoid vs numbacs", exact, reference)
    compare("flowstruct (SPH VGT) vs numbacs", ours, reference)


if __name__ == "__main__":
    sys.exit(main())
