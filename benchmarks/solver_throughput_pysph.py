"""PySPH 1.0b2's 3D dam break, timed for benchmarks/solver_throughput.py.

``pysph.examples.dam_break_3d --openmp`` with ``OMP_NUM_THREADS`` set to our thread count
and ``--disable-output``: from rest for a number of steps (``--max-steps``) or over a
stretch of simulated time (``--tf``). The time is PySPH's own "Run took: S secs" (the
stepping alone; its set-up and the compiled-code cache load are not in it). The fluid and
total particle counts come from its particle-array summary ("fluid: N", "Total: N"), the
steps from its ``profile_info.csv`` (calls of ``Integrator.stage1``, one per step).

Its scene: a fluid block 1.228 x 1 x 0.55 m in a 3.22 x 1 x 1 m tank, WendlandQuintic
kernel (Wendland C2 in 3D) with h = 1.3 dx (about 80 neighbours), Tait gamma 7,
c0 = 10 sqrt(2 g H), continuity density, alpha 0.25, XSPH 0.5, two acceleration
evaluations per step (benchmarks/baselines/README.md). dx = 0.03 gives 23,760 fluid
particles; its fluid count scales as dx^-3.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

#: One known point of PySPH's dam_break_3d: dx = 0.03 m gives 23,760 fluid particles.
PYSPH_DX, PYSPH_FLUID = 0.03, 23_760


def pysph_dx_for(n_fluid: float) -> float:
    """PySPH's ``--dx`` for about ``n_fluid`` fluid particles (its count goes as dx^-3)."""
    return round(PYSPH_DX * (PYSPH_FLUID / float(n_fluid)) ** (1.0 / 3.0), 5)


def _steps_from_profile(folder: Path):
    """Steps (calls of Integrator.stage1) and evaluations from PySPH's profile_info.csv."""
    path = folder / "profile_info.csv"
    if not path.exists():
        return None, None
    calls = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            calls[row["function"]] = calls.get(row["function"], 0) + int(row["calls"])
    evaluations = sum(v for k, v in calls.items() if k.startswith("acceleration_eval"))
    return calls.get("Integrator.stage1"), evaluations or None


def run_pysph(python, dx, threads, *, steps=None, end_time=None, hdx=None, timeout=3600):
    """Run PySPH's dam_break_3d once; a dict of its counts and rates.

    Exactly one of ``steps`` (from rest, ``--max-steps``) and ``end_time`` (``--tf``);
    ``hdx`` None keeps its own (1.3). With ``end_time`` the rates include simulated
    seconds per wall second (its own fixed step, 0.25 h / (1.1 c0)).
    """
    if (steps is None) == (end_time is None):
        raise ValueError("give steps or end_time")
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    with tempfile.TemporaryDirectory(prefix="pysph_db3d_") as d:
        cmd = [python, "-m", "pysph.examples.dam_break_3d", "--openmp", "--dx", f"{dx:g}",
               "--disable-output", "-d", d]
        cmd += ["--hdx", f"{hdx:g}"] if hdx is not None else []
        cmd += ["--max-steps", str(steps)] if steps is not None else ["--tf", f"{end_time:g}"]
        t0 = time.perf_counter()
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout,
                              check=False)
        wall = time.perf_counter() - t0
        text = done.stdout + done.stderr
        if done.returncode != 0:
            raise RuntimeError(f"PySPH failed ({done.returncode}): {' '.join(cmd)}\n"
                               f"{text[-2000:]}")
        taken, evaluations = _steps_from_profile(Path(d))
    took = float(re.search(r"Run took:\s*([0-9.eE+-]+)\s*secs", text).group(1))
    counts = {name: int(n) for name, n in re.findall(r"^\s*(\w+):\s*(\d+)\s*$", text,
                                                     re.MULTILINE)}
    fluid = counts.get("fluid")
    total = counts.get("Total") or sum(v for k, v in counts.items() if k != "Total")
    if taken is None:
        taken = steps  # --max-steps: it stops at exactly that many
    if taken is None or fluid is None:
        raise RuntimeError(f"could not parse PySPH's fluid count or steps from:\n{text[-2000:]}")
    return {
        "code": "pysph", "command": " ".join(cmd), "dx": dx, "threads": threads,
        "fluid": fluid, "particles": total, "counts": counts,
        "steps": taken, "evaluations": evaluations,
        "end_time": end_time, "seconds": took, "process_seconds": wall,
        "hdx": hdx if hdx is not None else 1.3,
        "neighbours_nominal": 4.0 / 3.0 * 3.141592653589793 * (2 * (hdx or 1.3)) ** 3,
        "simulated_per_wall_second": end_time / took if end_time else None,
        "fluid_particle_steps_per_second": fluid * taken / took,
        "particle_steps_per_second": total * taken / took,
    }


#: PySPH's 2D dam break (pysph.examples.dam_break_2d): column 1 x 2 m, c0 = 10 sqrt(2 g 2).
PYSPH_2D_CO = 10.0 * (2 * 9.81 * 2.0) ** 0.5

# Its example sets the particles' h and mass from its module's dx (0.03) and hdx (1.3),
# whatever --dx and --hdx say; the runner sets them from the options first.
_RUN_2D = """
import sys
import pysph.examples.dam_break_2d as e
e.dx, e.hdx = float(sys.argv[sys.argv.index('--dx') + 1]), float(sys.argv[sys.argv.index('--hdx') + 1])
e.h, e.m = e.hdx * e.dx, e.dx ** 2 * e.ro
e.DamBreak2D().run()
"""

# Per output frame of a run: t, the fluid's largest x, and its highest y within 0.1 a of
# the back wall, with the first frame's fluid bounds (the walls' faces are dx/2 beyond).
_READ_2D = """
import glob, json, re, sys
from pysph.solver.utils import iter_output
files = sorted(glob.glob(sys.argv[1] + '/*_[0-9]*.hdf5') + glob.glob(sys.argv[1] + '/*_[0-9]*.npz'),
               key=lambda f: int(re.search(r'_(\\d+)\\.\\w+$', f).group(1)))
rows = []
for sd, f in iter_output(files, 'fluid'):
    x, y = f.get('x'), f.get('y')
    if not rows:
        x0, y0 = float(x.min()), float(y.min())
    band = x < x0 + 0.1
    rows.append([float(sd['t']), float(x.max()), float(y[band].max()) if band.any() else y0])
print(json.dumps({"x0": x0, "y0": y0, "frames": rows}))
"""


def pysph_hdx_for(neighbours: float) -> float:
    """PySPH's ``--hdx`` for about ``neighbours`` neighbours (self included) on a cubic
    lattice in 3D: the support 2h holds 4/3 pi (2h/dx)^3 particles (1.3 gives about 74)."""
    return round(0.5 * (3.0 * neighbours / (4.0 * 3.141592653589793)) ** (1.0 / 3.0), 4)


def run_pysph_2d(python, dx, hdx, end_time, threads, *, timeout=3600):
    """PySPH's 2D dam break (its default scheme, WCSPH, adaptive step) at ``dx`` and
    ``hdx`` to ``end_time``: per frame ``t`` [s], the front ``Z = x_front / a`` and the
    residual height ``H = eta / (2a)`` (a = 1 m; the walls' faces dx/2 beyond the first
    frame's fluid, each particle standing for dx of fluid as ours do)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    dt = 0.125 * hdx * dx / PYSPH_2D_CO  # its initial step; frames every ~0.005 s
    with tempfile.TemporaryDirectory(prefix="pysph_db2d_") as d:
        cmd = [python, "-c", _RUN_2D, "--openmp", "--dx", f"{dx:g}", "--hdx", f"{hdx:g}",
               "--tf", f"{end_time:g}", "--pfreq", str(max(1, int(0.005 / dt))), "-d", d]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout,
                              check=False)
        if done.returncode != 0:
            raise RuntimeError(f"PySPH 2D failed ({done.returncode}):\n"
                               f"{(done.stdout + done.stderr)[-2000:]}")
        read = subprocess.run([python, "-c", _READ_2D, d], env=env, capture_output=True,
                              text=True, timeout=timeout, check=False)
        if read.returncode != 0:
            raise RuntimeError(f"reading PySPH's 2D frames failed:\n{read.stderr[-2000:]}")
    import json

    import numpy as np

    data = json.loads(read.stdout.strip().splitlines()[-1])
    t, x, y = np.array(data["frames"]).T
    wall, floor = data["x0"] - 0.5 * dx, data["y0"] - 0.5 * dx
    return {"t": t, "Z": x + 0.5 * dx - wall, "H": (y + 0.5 * dx - floor) / 2.0,
            "dx": dx, "hdx": hdx}
