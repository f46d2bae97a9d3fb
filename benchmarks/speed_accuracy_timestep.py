"""The time-step factors against the error they cost: the speed-accuracy ladder of issue 29.

Run by hand (not a test; about 6 minutes on 2 idle cores for the defaults)::

    python benchmarks/speed_accuracy_timestep.py
    python benchmarks/speed_accuracy_timestep.py --schemes paper --factors 0.25 0.4 \\
        --a-over-dx 20 --tg-nx 25

For each ``numerics.scheme`` and each factor ``f`` it sets ``numerics.cfl`` and
``numerics.force_factor`` both to ``f`` (the viscous factor stays the scene's) and runs:

- the 2D dam break (``dam_break_2d``) at each ``--a-over-dx`` to T = 3.4, against Martin &
  Moyce (1952): the front's largest and RMS |dZ| over their Table 2 [a] and the residual
  column height's largest |dH| over their Table 6 [2a] (benchmarks/speed_accuracy_cases.py
  ``run_dam_break``, the measures of tests/solver_tests/test_validation.py);
- the Taylor-Green vortices (``taylor_green_2d``, Re = 100) at each ``--tg-nx`` to
  ``--tg-end-time``: PySPH's l1 and linf speed errors and the mode-amplitude error, each the
  largest over the output frames (``run_taylor_green``).

Each row has its steps and wall time (``solver.run``, after an untimed warm run). Which
limit of the adaptive step binds (:meth:`solver.integrator.Stepper.dt_limits`: CFL, force
or viscous) is tallied per step on one run of each case and scheme at the first factor, at
``--tally-size`` (a/dx 10 and nx 16: the tally is a Python loop over the steps)
(the CFL and force limits both scale with ``f``, so which of them binds does not depend on
it). A run that stops (``SimulationError``) is a row that says so. The load average
(``uptime``) is printed before and after: on a shared machine the wall times move with it,
the errors and step counts do not.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import warnings
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import speed_accuracy_cases as cases  # noqa: E402


def binding_tally(name, overrides, end_time):
    """Steps of one run of scene ``name`` to ``end_time`` on which each limit of the
    adaptive step bound (a :class:`collections.Counter` over "cfl", "force", "viscous")."""
    import solver
    from solver.geometry import build_particles
    from solver.integrator import Stepper

    scene = solver.load_scene(name, end_time=end_time, **overrides)
    stepper = Stepper(scene, build_particles(scene))
    stepper.initialise()
    tally = Counter()
    try:
        while stepper.time < end_time * (1 - 1e-12):
            limits = stepper.dt_limits()
            tally[min(limits, key=limits.get)] += 1
            stepper.step(end_time)
    except solver.SimulationError:
        tally[f"stopped at t = {stepper.time:.3g} s"] = 1
    return tally


def _row(case, size, scheme, factor, run, settings, workdir):
    import solver

    try:
        r = run(settings, workdir)
    except solver.SimulationError as err:
        return f"| {case} {size} | {scheme} | {factor:g} | stopped: {str(err)[:60]} | | | | |"
    return (f"| {case} {size} | {scheme} | {factor:g} | {r['error']:.4f} | "
            f"{r.get('error2', math.nan):.4f} | {r.get('error3', math.nan):.4f} | "
            f"{r['steps']:,} | {r['wall_seconds']:.1f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta", "corrected"])
    parser.add_argument("--factors", type=float, nargs="+", default=[0.25, 0.3, 0.4, 0.5])
    parser.add_argument("--a-over-dx", type=float, nargs="+", default=[20.0, 40.0])
    parser.add_argument("--tg-nx", type=int, nargs="+", default=[25])
    parser.add_argument("--tg-end-time", type=float, default=2.0)
    parser.add_argument("--tally-size", type=float, nargs=2, default=[10.0, 16.0],
                        metavar=("A_OVER_DX", "NX"),
                        help="the binding-limit tally's dam break a/dx and Taylor-Green nx")
    parser.add_argument("--tally-schemes", nargs="*",
                        help="the schemes of the binding-limit tally (default: --schemes)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    uptime = lambda: subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"# time-step ladder, cfl = force_factor = f, {args.threads} threads; before: "
          f"{uptime()}")
    # The impact's peak speed passes c_s / 10 for a moment (the solver's Mach warning).
    warnings.filterwarnings("ignore", message=r"\|v\|max")
    for scheme in args.tally_schemes or args.schemes:
        base = {"numerics.scheme": scheme, "numerics.cfl": args.factors[0],
                "numerics.force_factor": args.factors[0]}
        db = binding_tally("dam_break_2d", {**base, "spacing": 1 / args.tally_size[0]}, 0.77)
        tg = binding_tally("taylor_green_2d", {**base, "spacing": 1 / args.tally_size[1]},
                           args.tg_end_time)
        print(f"# binding limit, {scheme}: dam break a/dx {args.tally_size[0]:g} {dict(db)}; "
              f"Taylor-Green nx {args.tally_size[1]:g} {dict(tg)}", flush=True)
    print("| case | scheme | f | error | error2 | error3 | steps | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as workdir:
        for scheme in args.schemes:
            for factor in args.factors:
                common = {"scheme": scheme, "cfl": factor, "force_factor": factor,
                          "threads": args.threads, "precision": "float64"}
                for a in args.a_over_dx:
                    print(_row("dam break a/dx", f"{a:g}", scheme, factor, cases.run_dam_break,
                               {**common, "a_over_dx": a}, workdir), flush=True)
                for nx in args.tg_nx:
                    print(_row("Taylor-Green nx", nx, scheme, factor, cases.run_taylor_green,
                               {**common, "nx": nx, "end_time": args.tg_end_time}, workdir),
                          flush=True)
    print("# dam break: error = front max |dZ| [a], error2 = its RMS, error3 = residual "
          "height max |dH| [2a]; Taylor-Green: l1, linf, mode amplitude (max over frames)")
    print(f"# after: {uptime()}")


if __name__ == "__main__":
    main()
