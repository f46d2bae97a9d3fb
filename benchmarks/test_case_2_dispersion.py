"""Test Case II's finding under each scheme: SPH-SPH against parent-child dispersion.

Run by hand (not a test; about 2 minutes per scheme at the default spacing on 2 cores)::

    python benchmarks/test_case_2_dispersion.py
    python benchmarks/test_case_2_dispersion.py --spacing 0.045 --schemes paper delta

The steps of notebooks/test_cases_2_3.ipynb for Test Case II, once per ``numerics.scheme``
(docs/method.md §5): run ``test_case_2_3`` to ``--seed`` s, classify the last frame
(corrected VGT, eq. 28 with eps_A = 0.5, eq. 29, Fig. 9 classes), pick the elliptic core
(:func:`flowstruct.pick_core`), rerun with a tracer child for each fluid particle within
2.5 dx of it, and follow both for ``--follow`` s. Prints the ratio of the SPH-SPH couples'
relative dispersion (eq. 30) to the parent-child couples', at the end and averaged over the
followed time: the paper reports about two orders of magnitude in Test Case II.

Measured (2026-12-24, 2 threads, load ~1.5):

| spacing | paper: end (mean) | delta: end (mean) | corrected |
|---|---|---|---|
| 0.07 m | 3.65 (5.72), 63 marked, 26 s | 2.47 (3.76), 61 marked, 14 s | stops at t = 0.94 s: a particle leaves through the floor |
| 0.045 m | 4.03 (6.29), 67 marked, 80 s | 3.75 (6.18), 67 marked, 97 s | not run |

The ratio does not depend on the scheme at 0.045 m; the gap to the paper's ~100 is not the
scheme's (README, "Schemes").
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import flowstruct
import solver
from solver.integrator import SimulationError


def elliptic_core(path: Path):
    """The elliptic core particle of the history's last frame, as the notebook picks it."""
    ds = flowstruct.open_history(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # smoothing-bound warnings at coarse sizes
        return flowstruct.pick_core(ds, "elliptic")


def dispersion_ratio(ds):
    """D_SPH / D_parent-child (eq. 30) after the seeding: (at the end, mean over time)."""
    mixed = flowstruct.make_pairs(ds, couple="parent")
    t_ref = mixed.attrs["time"]
    sph = flowstruct.make_pairs(ds, mixed.first.values, time=t_ref)
    d_sph = flowstruct.relative_dispersion(ds, sph)
    d_mixed = flowstruct.relative_dispersion(ds, mixed)
    ratio = (d_sph / d_mixed).where(d_mixed.time > t_ref)
    return float(ratio[-1]), float(ratio.mean()), int(mixed.first.size)


def run_scheme(scheme: str, args, folder: Path) -> dict:
    """Test Case II under one scheme: the core, the marked particles and the ratios."""
    base = {"spacing": args.spacing, "numerics.scheme": scheme}
    start = time.perf_counter()
    developed = folder / f"developed_{scheme}.nc"
    solver.run(solver.load_scene("test_case_2_3", {**base, "end_time": args.seed}),
               developed, progress=False, overwrite=True)
    core = elliptic_core(developed)
    scene = solver.load_scene("test_case_2_3", {
        **base, "end_time": args.seed + args.follow, "tracers.start": args.seed,
        "tracers.core_particle": int(core.particle), "tracers.radius": 2.5 * args.spacing})
    path = folder / f"test_case_2_{scheme}.nc"
    solver.run(scene, path, progress=False, overwrite=True)
    ds = flowstruct.open_history(path).sel(time=slice(args.seed - 1e-9, None)).load()
    end, mean, marked = dispersion_ratio(ds)
    return {"scheme": scheme, "core": core.position.values.round(3).tolist(),
            "marked": marked, "end": end, "mean": mean, "wall": time.perf_counter() - start}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spacing", type=float, default=0.07)
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta"])
    parser.add_argument("--seed", type=float, default=1.0, help="seeding time [s]")
    parser.add_argument("--follow", type=float, default=1.0, help="time followed [s]")
    args = parser.parse_args()
    print(f"# Test Case II, spacing {args.spacing} m, seeded at {args.seed} s, "
          f"followed {args.follow} s")
    print("| scheme | elliptic core [m] | marked | D_SPH / D_mixed, end | mean | wall s |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for scheme in args.schemes:
            try:
                r = run_scheme(scheme, args, Path(folder))
            except SimulationError as err:  # a scheme that goes unstable here
                print(f"| {scheme} | stopped: {err} | | | | |", flush=True)
                continue
            print(f"| {r['scheme']} | {r['core']} | {r['marked']} | {r['end']:.3g} | "
                  f"{r['mean']:.3g} | {r['wall']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
