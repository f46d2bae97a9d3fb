"""The pre-run memory estimate against the measured peak memory of real runs.

Run by hand (not a test)::

    python benchmarks/preflight_memory.py                      # the whole ladder
    python benchmarks/preflight_memory.py --only dam_break_3d  # the cases of one scene
    python benchmarks/preflight_memory.py --cold               # the smallest rungs, cold JIT
    python benchmarks/preflight_memory.py --only "dam_break_3d paper float64" --frames 30

Each rung of the ladder runs one scene at one spacing in a subprocess of its own, for a few
steps only (``end_time`` = ``output_interval`` = a few stable steps: the arrays are all
allocated by the first step, the first list build and the first frame), and reads that
subprocess's peak resident memory (``ru_maxrss`` of :func:`os.wait4`, the interpreter, numpy,
numba, netCDF4 and the compiled passes included). It prints and writes (``--out``, CSV and
a markdown table) the estimate of :func:`solver.preflight.estimate` beside it and their
ratio, which must be at least 1 at every rung: the check of a run's size
(:func:`solver.preflight.check_size`) relies on the estimate being an upper bound.

The cases cover both dimensions, every ``numerics.scheme``, both ``numerics.precision``,
tracers (one per fluid particle, the estimate's bound) and an inlet, and a periodic,
all-fluid scene (Taylor-Green). Each case first runs its smallest rung once, unrecorded, so
that numba's cache holds its passes and the rungs measure no compilation; ``--cold`` runs
instead only the smallest rung of each case, with an empty numba cache
(``NUMBA_CACHE_DIR``, a new temporary folder; the shared cache is left alone), so that
its peak includes the JIT compiler's memory, which
:data:`solver.memory_estimate.BASELINE_BYTES` must cover. The per-particle slope of each
case (a least-squares line through its rungs) is printed too, against the estimate's.

The frames of a long run add the netCDF chunk cache on top (up to 64 MiB per per-frame
variable, :func:`solver.memory_estimate.history_cache_bytes`); ``--frames N`` adds a rung
that writes N frames at the largest spacing of each case (N times longer).
``--from-csv FILE`` runs nothing: it puts today's estimate beside the peaks of an earlier
``--out`` CSV (for a change of the estimate's constants).

    python benchmarks/preflight_memory.py --from-csv preflight_memory.csv --out again

Results: docs/performance.md, *Memory estimate*.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

#: (case label, scene, spacings from small to large runs, overrides).
TRACERS_2D = {"tracers.radius": 100.0, "tracers.core": [0.5, 1.0]}
TRACERS_3D = {"tracers.radius": 100.0, "tracers.core": [0.5, 0.5, 1.0]}
DAM_2D = (0.02, 0.01, 0.0065, 0.005)
DAM_3D = (0.05, 0.035, 0.025, 0.02)
CASES = [
    *[(f"dam_break_2d {scheme} {precision}", "dam_break_2d", DAM_2D,
       {"numerics.scheme": scheme, "numerics.precision": precision})
      for scheme in ("paper", "delta", "corrected") for precision in ("float64", "float32")],
    *[(f"dam_break_3d {scheme} {precision}", "dam_break_3d", DAM_3D,
       {"numerics.scheme": scheme, "numerics.precision": precision})
      for scheme in ("paper", "delta", "corrected") for precision in ("float64", "float32")],
    ("dam_break_2d paper + tracers", "dam_break_2d", DAM_2D, TRACERS_2D),
    ("dam_break_3d paper + tracers", "dam_break_3d", DAM_3D[:3], TRACERS_3D),
    ("test_case_2_3 (3D inlet)", "test_case_2_3", (0.05, 0.035, 0.025), {}),
    ("taylor_green_2d corrected (periodic, all fluid)", "taylor_green_2d",
     (0.01, 0.005, 0.0025), {}),
]
#: Stable steps each rung runs (end_time = STEPS x the largest stable step cfl h / c_s).
STEPS = 4

CHILD = """
import json, sys
import solver
from solver.scene import load_scene
scene = load_scene(sys.argv[1], overrides=json.loads(sys.argv[2]))
summary = solver.run(scene, sys.argv[3], progress=False, overwrite=True)
print(json.dumps({"particles": summary.particles, "steps": summary.steps,
                  "frames": summary.frames}))
"""


def rung_overrides(scene_name, spacing, extra, frames=1):
    """The overrides of one rung: the spacing, and a run of :data:`STEPS` steps per frame."""
    from solver.scene import load_scene

    scene = load_scene(scene_name, overrides={**extra, "spacing": spacing})
    dt = scene.numerics.cfl * scene.smoothing_length / scene.fluid.c_s
    interval = STEPS * dt
    return {**extra, "spacing": spacing, "end_time": frames * interval,
            "output_interval": interval}


def measure(scene_name, overrides, folder, cache_dir=None):
    """Run a scene in a subprocess: (its peak resident memory in bytes, its summary)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    out = Path(folder) / "history.nc"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, scene_name, json.dumps(overrides),
                             str(out)], stdout=subprocess.PIPE, env=env, text=True)
    stdout = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{scene_name} {overrides}: the run failed ({proc.returncode})")
    return usage.ru_maxrss * 1024, json.loads(stdout.strip().splitlines()[-1])


def row_of(label, scene_name, overrides, folder, cache_dir=None):
    """One rung: measured peak, the estimate and its parts, their ratio."""
    from solver import preflight
    from solver.scene import load_scene

    peak, summary = measure(scene_name, overrides, folder, cache_dir)
    scene = load_scene(scene_name, overrides=overrides)
    size = preflight.estimate(scene)
    return {"case": label, "spacing": overrides["spacing"], "jit": "cold" if cache_dir else "warm",
            "particles": summary["particles"]["total"], "fluid": summary["particles"]["fluid"],
            "steps": summary["steps"], "frames": summary["frames"],
            "estimated_particles": int(size.particles), "cells": int(size.cells),
            "peak_mb": round(peak / 1e6, 1), "estimate_mb": round(size.memory_bytes / 1e6, 1),
            "ratio": round(size.memory_bytes / peak, 3)}


def slope(rows):
    """Least-squares bytes per particle of the warm rungs (measured, estimated)."""
    warm = [r for r in rows if r["jit"] == "warm"]
    if len(warm) < 2:
        return None, None
    n = [r["particles"] for r in warm]
    mean = sum(n) / len(n)

    def fit(values):
        vm = sum(values) / len(values)
        return (sum((a - mean) * (v - vm) for a, v in zip(n, values))
                / sum((a - mean) ** 2 for a in n)) * 1e6

    return fit([r["peak_mb"] for r in warm]), fit([r["estimate_mb"] for r in warm])


def run_case(case, folder, cold, rows, frames):
    """The rungs of one case (``cold``: its smallest rung only, with an empty numba cache;
    otherwise every rung, after a first run of the smallest that fills numba's cache)."""
    label, scene_name, spacings, extra = case
    case_rows = []
    if cold:
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
            over = rung_overrides(scene_name, spacings[0], extra)
            case_rows.append(row_of(label, scene_name, over, folder, cache))
            _print(case_rows[-1])
        rows.extend(case_rows)
        return
    measure(scene_name, rung_overrides(scene_name, spacings[0], extra), folder)
    for spacing in spacings:
        over = rung_overrides(scene_name, spacing, extra)
        case_rows.append(row_of(label, scene_name, over, folder))
        _print(case_rows[-1])
    if frames:
        over = rung_overrides(scene_name, spacings[-1], extra, frames)
        case_rows.append(row_of(label, scene_name, over, folder))  # its frames column says
        _print(case_rows[-1])
    measured, estimated = slope([r for r in case_rows if r["frames"] <= 2])
    if measured is not None:
        print(f"  slope: measured {measured:.0f} B/particle, estimate {estimated:.0f}")
    rows.extend(case_rows)


def _print(r):
    print(f"{r['case']:<48} dx {r['spacing']:<7g} {r['jit']} {r['particles']:>9,} particles "
          f"peak {r['peak_mb']:8.1f} MB  estimate {r['estimate_mb']:8.1f} MB  "
          f"ratio {r['ratio']:.2f}", flush=True)


def reestimate(path):
    """The rows of an earlier CSV with today's estimate beside their measured peaks."""
    from solver import preflight
    from solver.scene import load_scene

    cases = {label: (scene_name, extra) for label, scene_name, _, extra in CASES}
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            row.update({k: int(row[k]) for k in ("particles", "fluid", "steps", "frames")},
                       spacing=float(row["spacing"]), peak_mb=float(row["peak_mb"]))
            scene_name, extra = cases[row["case"]]
            frames = int(row["frames"]) - 1
            over = rung_overrides(scene_name, float(row["spacing"]), extra, max(1, frames))
            size = preflight.estimate(load_scene(scene_name, overrides=over))
            peak = float(row["peak_mb"]) * 1e6
            row.update(estimated_particles=int(size.particles), cells=int(size.cells),
                       estimate_mb=round(size.memory_bytes / 1e6, 1),
                       ratio=round(size.memory_bytes / peak, 3))
            rows.append(row)
            _print(row)
    return rows


def write(rows, out):
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    keys = ("case", "spacing", "jit", "particles", "frames", "peak_mb", "estimate_mb",
            "ratio")
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out.with_suffix('.csv')} and {out.with_suffix('.md')}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", help="the cases whose label starts with one "
                        "of these")
    parser.add_argument("--cold", action="store_true",
                        help="only the smallest rung of each case, with an empty numba cache")
    parser.add_argument("--frames", type=int, default=0,
                        help="also run the largest rung of each case to this many frames")
    parser.add_argument("--from-csv", help="recompute the estimates and ratios of the peaks "
                        "measured in this CSV (an earlier --out), running nothing")
    parser.add_argument("--out", default="preflight_memory",
                        help="CSV and markdown table path, without suffix")
    args = parser.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    if args.from_csv:
        rows = reestimate(args.from_csv)
    else:
        rows = []
        with tempfile.TemporaryDirectory(prefix="preflight-memory-") as folder:
            for case in CASES:
                if args.only is None or case[0].startswith(tuple(args.only)):
                    run_case(case, folder, args.cold, rows, args.frames)
    worst = min(r["ratio"] for r in rows)
    print(f"smallest estimate / peak: {worst:.3f}" + ("" if worst >= 1 else "  BELOW 1"))
    write(rows, args.out)
    return 0 if worst >= 1 else 1


if __name__ == "__main__":
    sys.exit(main())
