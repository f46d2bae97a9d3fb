"""Test Case I at a chosen resolution: the Fig. 7 numbers, and what they cost.

Run by hand (not a test); the coarse version runs in CI through notebooks/test_case_1.ipynb::

    python benchmarks/test_case_1.py                              # spacing 0.05 m, 2 alphas
    python benchmarks/test_case_1.py --spacing 0.027 --alpha 0.1 0.3 1.0 --workers 3
    python benchmarks/test_case_1.py --spacing 0.1 --out-dir /tmp/tc1    # a quick look
    python benchmarks/test_case_1.py --spacing 0.1 --scheme delta        # another scheme

Runs the scene ``test_case_1`` once per alpha (in parallel, one process each, through
:func:`flowstruct.batch.sweep.run_sweep`) until ``--after`` seconds after the inlet closes, then
reduces the frames from the closing time on to Q-R PDFs over eps_A
(:func:`flowstruct.batch.sweep.analyse_sweep`). Prints, per run, the particles, steps, wall time
and particle-steps per second; the variance of R over (alpha, eps_A) (Fig. 7) and whether
it falls along each axis; the reduction's wall time and the peak memory of this process.
The paper's size is about 200,000 fluid particles: ``--spacing 0.027``. Under
``--scheme delta`` the jet breaks through the floor at 0.1 m and finer, and the script says
which runs did not complete (README, "Schemes", where both schemes' numbers stand).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spacing", type=float, default=0.05)
    parser.add_argument("--alpha", type=float, nargs="+", default=[0.1, 0.3])
    parser.add_argument("--eps-A", type=float, nargs="+", default=[0.0, 0.25, 0.5],
                        dest="eps_A")
    parser.add_argument("--after", type=float, default=0.3,
                        help="seconds simulated (and reduced) after the inlet closes")
    parser.add_argument("--workers", type=int, default=None,
                        help="parallel runs (default: one per alpha, at most the cores)")
    parser.add_argument("--bins", type=int, default=60)
    parser.add_argument("--out-dir", default=None, help="keep the histories here")
    parser.add_argument("--scheme", default="paper",
                        help="numerics.scheme (default paper, the scene's own)")
    args = parser.parse_args(argv)

    import solver
    from flowstruct.batch.sweep import analyse_sweep, run_sweep, variance_trend
    from solver.geometry import build_particles
    from solver.inlet import Inlet

    base = {"spacing": args.spacing, "numerics.scheme": args.scheme}
    scene = solver.load_scene("test_case_1", overrides=base)
    particles = build_particles(scene)
    inlet = Inlet(scene, first_id=particles.id.size,
                  initial_fluid_mass=float(particles.mass[particles.kind == 0].sum()))
    t_close = inlet.closing_time
    t_end = round(t_close + args.after, 6)
    n_fluid_end = int((particles.kind == 0).sum()) + inlet.capacity
    print(f"# Test Case I, spacing {args.spacing} m, scheme {args.scheme}: {n_fluid_end:,} fluid particles at the "
          f"end, {int((particles.kind == 1).sum()):,} wall particles; {inlet.describe()}")
    print(f"# inlet closes at t = {t_close:.3f} s; runs end at {t_end:.3f} s")

    out_dir = Path(args.out_dir) if args.out_dir else Path(tempfile.mkdtemp(prefix="tc1_"))
    t0 = time.perf_counter()
    runs = run_sweep("test_case_1", {"numerics.alpha": args.alpha}, out_dir,
                     overrides={**base, "end_time": t_end},
                     n_workers=args.workers, threads_per_worker=1, progress=False)
    sweep_seconds = time.perf_counter() - t0
    print(f"# runs ({sweep_seconds:.1f} s wall for all, in parallel):")
    for alpha in runs.alpha.values:
        r = runs.sel(alpha=alpha)
        print(f"  alpha {alpha:g}: {r.status.values!s}, {int(r.steps):,} steps, "
              f"{float(r.wall_seconds):.1f} s, "
              f"{float(r.particle_steps_per_second):.3g} particle-steps/s")

    failed = [float(a) for a in runs.alpha.values
              if str(runs.sel(alpha=a).status.values) != "completed"]
    if failed:  # e.g. the delta scheme's jet, which breaks through the floor (README)
        print(f"# no Fig. 7 numbers: the runs at alpha {failed} did not complete")
        return 1

    t0 = time.perf_counter()
    sweep = analyse_sweep(runs, args.eps_A, time_range=(t_close - 1e-9, t_end + 1e-9),
                          bins=args.bins, progress=False)
    reduce_seconds = time.perf_counter() - t0
    sweep.to_netcdf(out_dir / "sweep.nc")
    print(f"# reduction over eps_A {args.eps_A}: {reduce_seconds:.1f} s, "
          f"{int(sweep['count'].min()):,} samples per PDF")
    print("# var(R) (Fig. 7), rows alpha, columns eps_A:")
    print(sweep.R_var.transpose("alpha", "eps_A").to_pandas().to_string(float_format="%.5f"))
    trend = variance_trend(sweep)
    for name in trend.data_vars:
        if name.startswith(("falls", "change")):
            values = trend[name].values
            shown = values.tolist() if values.dtype == bool else values.round(4).tolist()
            print(f"  {name}: {shown}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"# peak RSS of this process {peak:.0f} MiB; histories in {out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
