"""Solver throughput on the 3D dam break: particle-steps/s, pair interactions/s, peak memory.

Run by hand (not a test)::

    python benchmarks/solver_throughput.py                      # ~50k and ~200k particles
    python benchmarks/solver_throughput.py --sizes 50000 --steps 100 --neighbours 80
    python benchmarks/solver_throughput.py --pysph .baselines/pysph-venv/bin/python

Each size runs in its own process (so peak memory is that run's own), with float64 (or
``--precision float32``) and the requested number of threads (default 2). The neighbour
list is rebuilt when a particle has moved half its skin, as in a real run; from rest that
is rare, so ``--rebuild-every-step`` gives the worst case as well. The first evaluation (numba compilation or cache
load) is excluded from the rates. Pair interactions are counted as the neighbours of every
fluid particle (self excluded) visited by one density pass plus one force pass, times two
evaluations per step.

With ``--pysph PYTHON`` it also times PySPH's own 3D dam break in the same session
(``pysph.examples.dam_break_3d --openmp --dx 0.03``, installed by benchmarks/baselines/pysph_setup.sh) and
prints our rate as a ratio of PySPH's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time


def spacing_for(n_fluid_target: float) -> float:
    # dam_break_3d's fluid column is a x a x 2a with a = 1 m: N_fluid = 2 / dx^3.
    return (2.0 / n_fluid_target) ** (1.0 / 3.0)


def one_run(spacing, steps, neighbours, threads, rebuild_every_step=False,
            precision="float64"):
    """Child process: run the scene for `steps` steps and print a JSON line of numbers."""
    import numba
    import numpy as np

    import solver
    from solver.core.neighbours import neighbour_list
    from solver.geometry import build_particles
    from solver.integrator import Stepper

    numba.set_num_threads(threads)
    scene = solver.load_scene("dam_break_3d", spacing=spacing, neighbours=neighbours,
                              end_time=10.0, output_interval=10.0,
                              **{"numerics.precision": precision})
    stepper = Stepper(scene, build_particles(scene))
    t0 = time.perf_counter()
    stepper.initialise()
    stepper.step(10.0)  # warm: every kernel compiled (or loaded) and run once
    setup = time.perf_counter() - t0
    stepper.timers.reset()
    t0 = time.perf_counter()
    builds0 = stepper.list_builds
    for _ in range(steps):
        if rebuild_every_step:
            stepper._list_origin = None  # worst case: sort and rebuild the list every step
        stepper.step(10.0)
    seconds = time.perf_counter() - t0
    builds = stepper.list_builds - builds0

    # Neighbours of fluid particles within the support (self excluded), from a fresh list.
    *_, count, _ = neighbour_list(stepper.position, stepper.kind, stepper.grid,
                                  stepper.kernel.support)
    fluid = stepper.kind == 0
    counts = count + 1  # self included, as the neighbour target counts
    pairs_per_eval = float(np.sum(count[fluid]))
    n = stepper.ids.size
    stage = stepper.timers.seconds
    total_stage = sum(stage.values())
    print(json.dumps({
        "particles": n, "fluid": int(fluid.sum()), "steps": steps, "threads": threads,
        "spacing": spacing, "smoothing_length": stepper.kernel.h,
        "mean_neighbours": float(np.mean(counts[fluid])),
        "list_builds_per_step": builds / steps,
        "seconds": seconds, "setup_seconds": setup,
        "particle_steps_per_second": n * steps / seconds,
        # two evaluations per step, each one density pass and one force pass
        "pair_interactions_per_second": 4 * pairs_per_eval * steps / seconds,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "stage_share": {k: v / total_stage for k, v in stage.items()},
    }))


def pysph_rate(python, steps, threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    with tempfile.TemporaryDirectory() as d:
        cmd = [python, "-m", "pysph.examples.dam_break_3d", "--openmp", "--dx", "0.03",
               "--max-steps", str(steps), "--disable-output", "-d", d]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    took = float(re.search(r"Run took:\s*([0-9.]+)\s*secs", out).group(1))
    # PySPH prints the particle counts per array; the baseline README gives 46,656 in all.
    counts = [int(c) for c in re.findall(r"(\d+) particles", out)]
    n = sum(counts) if counts else 46656
    return {"particles": n, "steps": steps, "seconds": took,
            "particle_steps_per_second": n * steps / took}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[50_000, 200_000],
                        help="target fluid particle counts (default: 50k 200k)")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--neighbours", type=float, default=80.0,
                        help="target neighbour count (PySPH's baseline has about 80)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--pysph", metavar="PYTHON",
                        help="python of a PySPH 1.0b2 venv, to time the baseline side by side")
    parser.add_argument("--rebuild-every-step", action="store_true",
                        help="sort and rebuild the neighbour list every step (worst case; "
                             "by default it is rebuilt when a particle has moved half the skin)")
    parser.add_argument("--precision", default="float64", choices=["float64", "float32"])
    parser.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        sp, st, nb, th, rb, pr = args.child
        one_run(float(sp), int(st), float(nb), int(th), rb == "1", pr)
        return

    load = os.getloadavg()[0]
    print(f"# solver throughput, 3D dam break from rest, {args.precision}, {args.threads} threads, "
          f"neighbours {args.neighbours:g}, {args.steps} steps, "
          f"{'list rebuilt every step, ' if args.rebuild_every_step else ''}"
          f"load average {load:.2f}")
    results = []
    for size in args.sizes:
        sp = spacing_for(size)
        cmd = [sys.executable, __file__, "--child", str(sp), str(args.steps),
               str(args.neighbours), str(args.threads), "1" if args.rebuild_every_step else "0",
               args.precision]
        line = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        r = json.loads(line.strip().splitlines()[-1])
        results.append(r)
        shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["stage_share"].items())
        print(f"{r['particles']:>9,d} particles ({r['fluid']:,} fluid), "
              f"{r['mean_neighbours']:.1f} neighbours, "
              f"{r['list_builds_per_step']:.2f} list builds/step: "
              f"{r['particle_steps_per_second']:.3g} particle-steps/s, "
              f"{r['pair_interactions_per_second']:.3g} pair interactions/s, "
              f"peak RSS {r['peak_rss_mib']:.0f} MiB, set-up {r['setup_seconds']:.1f} s\n"
              f"          step share: {shares}")
    if args.pysph:
        base = pysph_rate(args.pysph, args.steps * 2, args.threads)
        print(f"PySPH 1.0b2 dam_break_3d --dx 0.03: {base['particles']:,} particles, "
              f"{base['particle_steps_per_second']:.3g} particle-steps/s")
        for r in results:
            print(f"  ratio ours/PySPH at {r['particles']:,} particles: "
                  f"{r['particle_steps_per_second'] / base['particle_steps_per_second']:.2f}")


if __name__ == "__main__":
    main()
