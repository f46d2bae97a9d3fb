"""Is the 2D dam break converged? The surge front and the water height at the back wall at
two resolutions, for each scheme (issue 14: a/40 and a/80 agree within 0.02 of 2a).

Run by hand (not a test; about 5 minutes on 2 cores for the defaults)::

    python benchmarks/dam_break_convergence.py
    python benchmarks/dam_break_convergence.py --resolutions 20 40 --schemes paper

For each scheme and each ``a/dx`` it runs the bundled ``dam_break_2d`` (a = 1 m, column
2a high) to ``T = t sqrt(2 g / a)`` = ``--end-T`` and reads from each frame:

- the **front** ``Z = x_front / a``: the largest x of a fluid particle plus dx/2 (the
  particle stands for a square of side dx);
- the **height at the back wall** ``eta = y_top / (2a)``: the highest fluid particle within
  ``--wall-band`` a of the wall at x = 0, plus dx/2.

Then it prints both on a common T grid and, for each pair of successive resolutions, the
largest differences over T in units of the column height 2a, which is what the target is
stated in; and for each run the largest miss against Martin & Moyce: the front against
their Table 2, the height against their Table 6 (both in tests/data/reference/; Table 6's
tau = t sqrt(g/a) is T / sqrt 2). ``--set KEY=VALUE`` changes the scene for every run.

Measured at cfl = force_factor = 0.25, the defaults then (0.5 since issue 29: the
speed-accuracy ladder in docs/method.md §1, "Time step", found the same errors) (2026-12-24,
2 threads, load ~1-2 from a second run beside; to T = 3, before the
surge reaches the far wall), ``--set numerics.alpha=...``:

| scheme, alpha | front, a/40 vs a/80 | height, a/40 vs a/80 | a/80: front / height vs M&M | a/80 run |
|---|---|---|---|---|
| paper, 0.1 | 0.063 x 2a | 0.012 x 2a | 0.210 a / 0.079 x 2a | 57 s |
| delta, 0.1 | 0.056 | 0.018 | 0.244 / 0.064 | 56 s |
| paper, 0.05 / delta, 0.05 | 0.036 / 0.035 | 0.009 / 0.018 | 0.246 / 0.066 (paper) | 59 / 51 s |
| paper, 0.02 / delta, 0.02 | 0.032 / 0.028 | 0.013 / 0.009 | | 52 / 54 s |
| **paper, 0.01 (the scene's)** | **0.017** | **0.008** | 0.313 / 0.032 | 65 s |
| delta, 0.01 | 0.021 (a/20 vs a/40: 0.025) | 0.009 | 0.342 / 0.019 | 55 s |
| delta, 0 / paper, 0 | 0.016 / 0.041 | 0.005 / 0.043 | 0.405 / 0.014, 0.514 / 0.059 | 80 / 60 s |

In 3D (``--scene dam_break_3d --schemes paper --resolutions 20 40``, the scene's alpha
0.01): a/20 vs a/40 differ by at most 0.013 x 2a (front) and 0.006 x 2a (height); a/40
misses Martin & Moyce's front by 0.297 a and their height by 0.032 x 2a; 76 s and 1001 s.

Less artificial viscosity converges (it acts as a viscosity ~alpha h c_s / 8, which falls
with h) and brings the column height to Martin & Moyce's, while the front runs ahead of
theirs by their gate's delay (docs/method.md §1, "Dam break"). The delta scheme at
alpha <= 0.01 does not survive the splash off the far wall (T > 3.6, its carried density
drifts), so the scene takes the paper scheme at 0.01.
"""

from __future__ import annotations

import argparse
import itertools
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from dam_break_front import FRONT_TABLE, HEIGHT_TABLE, read_reference

import solver
from flowstruct import open_history
from solver.scene import parse_override

G, A = 9.81, 1.0  # gravity [m s-2]; the column width a [m] of the bundled scene


def run_case(scheme: str, a_over_dx: int, args, folder: Path) -> dict:
    """One run; its front and wall height against T."""
    dx = A / a_over_dx
    t_end = args.end_T / math.sqrt(2 * G / A)
    overrides = {"spacing": dx, "end_time": t_end, "output_interval": t_end / 40,
                 "numerics.scheme": scheme, **args.overrides}
    scene = solver.load_scene(args.scene, overrides)
    out = folder / f"dam_{scheme}_{a_over_dx}.nc"
    start = time.perf_counter()
    summary = solver.run(scene, out, progress=False, overwrite=True)
    wall = time.perf_counter() - start
    with open_history(out) as ds:
        fluid = ds.kind.values == 0
        x = ds.position.values[:, fluid, 0]
        y = ds.position.values[:, fluid, scene.dimension - 1]  # up: y in 2D, z in 3D
        T = ds.time.values * math.sqrt(2 * G / A)
    return {"T": T, "front": (x.max(axis=1) + dx / 2) / A, "wall": wall,
            "status": summary.status, "height": wall_height(x, y, dx, args.wall_band * A)}


def wall_height(x, y, dx, band):
    """eta = (highest fluid particle within ``band`` of the wall + dx/2) / (2a), per frame."""
    near = x < band
    top = np.where(near, y, -np.inf).max(axis=1)
    return (top + dx / 2) / (2 * A)


def compare(results: dict, schemes, resolutions, grid):
    """The table of Z and eta on ``grid`` and the largest differences between resolutions."""
    for scheme in schemes:
        print(f"\nscheme {scheme!r}")
        header = "  T    " + "".join(f"  Z a/{n:<4d} eta a/{n:<4d}" for n in resolutions)
        print(header)
        curves = {n: (np.interp(grid, results[scheme, n]["T"], results[scheme, n]["front"]),
                      np.interp(grid, results[scheme, n]["T"], results[scheme, n]["height"]))
                  for n in resolutions}
        for k, T in enumerate(grid):
            print(f"  {T:4.2f} " + "".join(f"  {curves[n][0][k]:9.3f} {curves[n][1][k]:10.3f}"
                                          for n in resolutions))
        for coarse, fine in itertools.pairwise(resolutions):
            dz = np.abs(curves[coarse][0] - curves[fine][0]).max() / 2  # Z in a: x 2a
            de = np.abs(curves[coarse][1] - curves[fine][1]).max()
            print(f"  a/{coarse} vs a/{fine}: front differs by at most {dz:.3f} x 2a, "
                  f"wall height by {de:.3f} x 2a (target 0.02)")
        for n in resolutions:
            r = results[scheme, n]
            front, height = against_martin_moyce(r)
            print(f"  a/{n}: {r['status']}, {r['wall']:.0f} s; against Martin & Moyce, largest "
                  f"miss of the front {front:.3f} a (Table 2), of the wall height "
                  f"{height:.3f} x 2a (Table 6)")


def against_martin_moyce(result):
    """The largest |Z - Z_MM| (in a) over Table 2 and |eta - H_MM| (in 2a) over Table 6,
    at the table's times that the run reached (no gate-release time shift)."""
    front = read_reference(FRONT_TABLE)
    height = read_reference(HEIGHT_TABLE)
    T, tau = result["T"], result["T"] / math.sqrt(2)  # Table 6's tau = t sqrt(g/a) = T/sqrt 2
    on_front, on_height = front["T"] <= T[-1], height["tau"] <= tau[-1]
    dz = np.interp(front["T"][on_front], T, result["front"]) - front["Z"][on_front]
    de = np.interp(height["tau"][on_height], tau, result["height"]) - height["H"][on_height]
    return float(np.abs(dz).max()), float(np.abs(de).max())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="dam_break_2d",
                        help="dam_break_2d (default) or dam_break_3d (up is z there)")
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta"])
    parser.add_argument("--resolutions", nargs="+", type=int, default=[40, 80],
                        help="a / dx (default 40 80)")
    parser.add_argument("--end-T", type=float, default=3.0,
                        help="T = t sqrt(2 g / a) to run to (default 3.0, before the far wall)")
    parser.add_argument("--wall-band", type=float, default=0.1,
                        help="width by the back wall, in a, for the height (default 0.1)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a scene override for every run, as "
                        "`solver run --set` takes it (e.g. numerics.alpha=0.02); repeatable")
    args = parser.parse_args(argv)
    args.overrides = dict(parse_override(text) for text in args.overrides)
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for scheme in args.schemes:
            for n in args.resolutions:
                results[scheme, n] = run_case(scheme, n, args, Path(folder))
    grid = np.round(np.arange(0.5, args.end_T + 1e-9, 0.25), 2)
    compare(results, args.schemes, args.resolutions, grid)


if __name__ == "__main__":
    main()
