"""Which scheme puts the dam break's surge front closer to Martin & Moyce (1952), at what cost?

Run by hand (not a test; about 4 minutes on 2 cores for the defaults)::

    python benchmarks/dam_break_front.py
    python benchmarks/dam_break_front.py --cases 2d:25 3d:20 --schemes paper delta

Each case is ``SCENE:a/dx`` (``2d`` is ``dam_break_2d``, ``3d`` is ``dam_break_3d``, with
a = 1 m). Each runs to T = t sqrt(2 g / a) = 3.4, past the last point of Martin & Moyce's
Table 2 (tests/data/reference/, T = 0.41 .. 3.33), under each scheme, and prints the front
``Z = (x_front + dx/2) / a`` against the table, as tests/solver_tests/test_validation.py
checks it: the largest and the RMS difference over the table in units of a, and the
established surge speed dZ/dT over T in [1.5, 3] as a ratio to theirs. The wall time is
the whole run (set-up included, numba's cache warm).

It also prints the residual column height at the back wall against their Table 6
(``max |dH|`` in units of 2a, over the table's times the run reached, tau <= 2.4).
``--set KEY=VALUE`` changes the scene for every run.

Measured at alpha = 0.1, the scenes' value then, and cfl = force_factor = 0.25, the
defaults then (2026-12-24, 2 threads, load ~1.5, this
script's runs alone; the same numbers in a second run, wall times within 20% for the short
2D runs):

| case | paper: max / RMS / speed | delta: max / RMS / speed | delta's wall time |
|---|---|---|---|
| 2D, a/dx 25 | 0.145 a / 0.085 a / 0.892 | 0.183 a / 0.107 a / 0.909 | 0.83x |
| 2D, a/dx 40 | 0.177 a / 0.111 a / 0.928 | 0.202 a / 0.138 a / 0.934 | 0.86x |
| 3D, a/dx 12.5 (the main job) | 0.357 a / 0.177 a / 0.830 | 0.243 a / 0.119 a / 0.847 | 0.93x |
| 3D, a/dx 20 (the scene's) | 0.181 a / 0.107 a / 0.856 | 0.203 a / 0.116 a / 0.861 | 0.93x |

Both schemes run ahead of the measured front early on (M&M's gate and floor friction hold
the real front back) and below its speed later. The delta scheme is cheaper per step (no
summation-density sweep) and closer at coarse spacings (a/dx <= 12.5; also a/dx 10 in
docs/speed_accuracy.md: 0.234 a against 0.368 a), but at the scenes' own spacings the paper
scheme's front is as close or closer, and the surge speeds agree within 2%: the dam-break
scenes keep the paper scheme (README, "Schemes").

Then alpha 0.1 against 0.01 under the paper scheme, with the residual height (2026-12-24,
``--cases 3d:12.5 3d:20 --schemes paper --set numerics.alpha=...``, load ~2):

| case | alpha 0.1: max / speed / height | alpha 0.01: max / speed / height |
|---|---|---|
| 3D, a/dx 12.5 | 0.357 a / 0.830 / 0.129 x 2a | 0.262 a / 1.011 / 0.043 x 2a |
| 3D, a/dx 20 | 0.181 a / 0.856 / 0.152 x 2a | 0.345 a / 0.985 / 0.038 x 2a |

At 0.01 the surge runs at Martin & Moyce's speed and the column drains as theirs does; the
front leads by their gate's delay. The scenes take 0.01 (docs/method.md §1, "Dam break").
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import solver
from flowstruct import open_history
from solver.scene import parse_override

G, A = 9.81, 1.0  # gravity [m s-2]; the column width a [m] of the bundled scenes
REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference"
FRONT_TABLE = "martin_moyce_1952_n2_2_front_table2.csv"  # columns T and Z
HEIGHT_TABLE = "martin_moyce_1952_n2_2_residual_height_table6.csv"  # columns tau and H
SCENES = {"2d": "dam_break_2d", "3d": "dam_break_3d"}


def read_reference(name: str = FRONT_TABLE) -> np.ndarray:
    """A table of tests/data/reference/ (Martin & Moyce's Table 2 by default, n^2 = 2)."""
    lines = [line for line in (REFERENCE / name).read_text(encoding="utf-8").splitlines()
             if not line.startswith("#")]
    return np.genfromtxt(lines, delimiter=",", names=True, dtype=None, encoding=None)


def front_miss(t, Z, table) -> dict:
    """The front ``Z = x_front / a`` at times ``t`` [s] against Table 2: max and RMS |dZ|
    [a], and the surge speed dZ/dT over T in [1.5, 3] as a ratio to theirs."""
    T = np.asarray(t) * math.sqrt(2 * G / A)
    simulated = np.interp(table["T"], T, Z)
    miss = simulated - table["Z"]
    late = (table["T"] >= 1.5) & (table["T"] <= 3.0)
    speed = np.polyfit(table["T"][late], simulated[late], 1)[0]
    measured = np.polyfit(table["T"][late], table["Z"][late], 1)[0]
    return {"max": float(np.abs(miss).max()), "rms": float(np.sqrt(np.mean(miss**2))),
            "speed_ratio": float(speed / measured)}


def height_miss(t, H, table) -> float:
    """The residual column height ``H = eta / (2a)`` at times ``t`` [s] against Table 6:
    the largest |H - H_MM| over the table's times the run reached (tau = t sqrt(g / a))."""
    tau = np.asarray(t) * math.sqrt(G / A)
    reached = table["tau"] <= tau[-1]
    if not reached.any():
        return math.nan
    return float(np.abs(np.interp(table["tau"][reached], tau, H) - table["H"][reached]).max())


def front_errors(scene, ds, table) -> dict:
    """The front against the table (:func:`front_miss`), ``Z = (x_front + dx/2) / a``."""
    fluid = ds.kind.values == 0
    front = ds.position.values[:, fluid, 0].max(axis=1) + 0.5 * scene.spacing
    return front_miss(ds.time.values, front / A, table)


def height_error(scene, ds, table, band=0.1) -> float:
    """The residual column height against Table 6 (:func:`height_miss`): H = (the highest
    fluid particle within ``band`` a of the back wall + dx/2) / (2a)."""
    up = scene.dimension - 1
    fluid = ds.kind.values == 0
    x, z = ds.position.values[:, fluid, 0], ds.position.values[:, fluid, up]
    H = (np.where(x < band * A, z, -np.inf).max(axis=1) + 0.5 * scene.spacing) / (2 * A)
    return height_miss(ds.time.values, H, table)


def run_case(case: str, scheme: str, tables, folder: Path, overrides=None) -> dict:
    """One run of ``case`` (``2d:25``) under ``scheme``: its front and height errors and
    wall time; ``overrides`` are more scene values (``numerics.alpha``, ...)."""
    key, a_over_dx = case.split(":")
    scene = solver.load_scene(SCENES[key], {
        "spacing": A / float(a_over_dx), "end_time": 3.4 / math.sqrt(2 * G / A),
        "output_interval": 0.01, "numerics.scheme": scheme, **(overrides or {})})
    out = folder / f"{key}_{a_over_dx}_{scheme}.nc"
    start = time.perf_counter()
    summary = solver.run(scene, out, progress=False, overwrite=True)
    wall = time.perf_counter() - start
    with open_history(out) as ds:
        errors = front_errors(scene, ds, tables[0])
        errors["height"] = height_error(scene, ds, tables[1])
    return {"case": case, "scheme": scheme, "wall": wall, "steps": summary.steps, **errors}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["2d:25", "2d:40", "3d:12.5", "3d:20"],
                        help="SCENE:a/dx, SCENE 2d or 3d (default 2d:25 2d:40 3d:12.5 3d:20)")
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta"])
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a scene override for every run, as "
                        "`solver run --set` takes it (e.g. numerics.alpha=0.01); repeatable")
    args = parser.parse_args()
    overrides = dict(parse_override(text) for text in args.overrides)
    tables = read_reference(FRONT_TABLE), read_reference(HEIGHT_TABLE)
    # The impact's peak speed passes c_s / 10 for a moment (the solver's Mach warning).
    warnings.filterwarnings("ignore", message=r"\|v\|max")
    print("| case | scheme | max |dZ| [a] | RMS |dZ| [a] | surge speed / M&M | max |dH| [2a] "
          "| steps | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for case in args.cases:
            for scheme in args.schemes:
                r = run_case(case, scheme, tables, Path(folder), overrides)
                print(f"| {r['case']} | {r['scheme']} | {r['max']:.3f} | {r['rms']:.3f} | "
                      f"{r['speed_ratio']:.3f} | {r['height']:.3f} | {r['steps']:,} | "
                      f"{r['wall']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
