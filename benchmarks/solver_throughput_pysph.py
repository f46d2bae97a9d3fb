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


def run_pysph(python, dx, threads, *, steps=None, end_time=None, timeout=3600):
    """Run PySPH's dam_break_3d once; a dict of its counts and rates.

    Exactly one of ``steps`` (from rest, ``--max-steps``) and ``end_time`` (``--tf``).
    """
    if (steps is None) == (end_time is None):
        raise ValueError("give steps or end_time")
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    with tempfile.TemporaryDirectory(prefix="pysph_db3d_") as d:
        cmd = [python, "-m", "pysph.examples.dam_break_3d", "--openmp", "--dx", f"{dx:g}",
               "--disable-output", "-d", d]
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
        "fluid_particle_steps_per_second": fluid * taken / took,
        "particle_steps_per_second": total * taken / took,
    }
