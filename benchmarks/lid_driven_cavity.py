"""The lid-driven cavity against Ghia, Ghia & Shin (1982): centreline velocities by resolution.

Run by hand::

    python benchmarks/lid_driven_cavity.py                     # Re = 100, nx = 15 .. 35
    python benchmarks/lid_driven_cavity.py --nx 25 50 --end-time 15
    python benchmarks/lid_driven_cavity.py --re 1000 --nx 50 100 --end-time 60
    python benchmarks/lid_driven_cavity.py --histories runs/   # keep (and reuse) the runs

For each resolution ``nx = L / dx`` it runs the bundled ``lid_driven_cavity`` scene
(spacing ``1 / nx``, viscosity ``U L / Re``) to ``--end-time``, then takes the last frame:

* **steady state**: the kinetic energy's relative change per unit time over the last
  ``STEADY_WINDOW`` (2 L/U), the slope of a straight line fitted to ``E(t)`` there over
  its mean, is reported beside the criterion ``STEADY_RATE`` (1e-3 per unit time); a run
  that misses it is flagged "not steady", and its errors hold the start-up transient too;
* **centreline profiles**: ``u(y)`` on ``x = 0.5`` and ``v(x)`` on ``y = 0.5`` at the
  abscissae of Ghia et al.'s Tables I and II, interpolated from the particles by
  :func:`flowstruct.velocity_gradient_at` (the first-order consistent, corrected
  interpolation; fluid and wall particles, so that the lid's velocity enters near the lid
  as it does in the solver's sums);
* **error**: the largest ``|u - u_Ghia|`` and ``|v - v_Ghia|`` over the tables' interior
  rows (the rows on the walls, ``y = 0, 1`` and ``x = 0, 1``, hold the boundary condition
  itself), as a fraction of the lid speed; the issue's target at Re = 100 is 2%.

One figure (``--figure``) shows the two profiles per resolution with Ghia's points.
The results are in docs/validation.md ("Lid-driven cavity"). Measured 2026-12-25 (2
threads, shared 2-core machine at load 7-20), Re = 100, t = 10, largest error of U:

    nx      15      20     25     30     35
    error   10.5%   5.7%   3.6%   1.79%  1.58%     (nx 30 and 35: within the 2% target)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import solver
from flowstruct import open_history, velocity_gradient_at

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "reference"
U_TABLE = REFERENCE / "ghia_1982_table1_u_vertical_centreline.csv"
V_TABLE = REFERENCE / "ghia_1982_table2_v_horizontal_centreline.csv"
#: The steady-state criterion: relative kinetic-energy change per unit time [1/s], fitted
#: over the last STEADY_WINDOW [s] of the run.
STEADY_RATE = 1e-3
STEADY_WINDOW = 2.0
U_LID = 1.0  # the scene's lid speed [m/s]; L = 1 m


def ghia(table: Path, re: int) -> tuple[np.ndarray, np.ndarray]:
    """(coordinate, velocity / U_lid) of one of Ghia et al.'s tables at Reynolds number
    ``re`` (a column Re100, Re400, Re1000, ...)."""
    lines = [line for line in table.read_text().splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    return data[:, 1], data[:, header.index(f"Re{re}")]


def run_history(nx: int, re: int, end_time: float, folder: Path, threads: int) -> Path:
    """The history of the cavity at ``nx`` particles across, run unless ``folder`` holds
    it already (same resolution, Reynolds number and end time)."""
    out = folder / f"ldc_re{re}_nx{nx}_t{end_time:g}.nc"
    if out.exists():
        return out
    scene = solver.load_scene("lid_driven_cavity", {
        "spacing": 1.0 / nx, "end_time": end_time, "output_interval": 0.5,
        "fluid.viscosity": U_LID * 1.0 / re})
    t0 = time.perf_counter()
    summary = solver.run(scene, str(out), progress=False, threads=threads)
    print(f"#   nx = {nx}: {summary.particles['total']:,} particles, {summary.steps:,} steps, "
          f"{time.perf_counter() - t0:.0f} s wall, load {os.getloadavg()[0]:.2f}", flush=True)
    return out


def kinetic_energy(ds) -> np.ndarray:
    """The fluid's kinetic energy per frame [J per metre of depth]."""
    fluid = ds.kind.values == 0
    mass = ds.mass.values
    mass = mass[..., fluid] if mass.ndim == 1 else mass[:, fluid]
    speed2 = (ds.velocity.values[:, fluid] ** 2).sum(axis=-1)
    return 0.5 * (mass * speed2).sum(axis=-1)


def steady_rate(ds) -> float:
    """Relative kinetic-energy change per unit time over the run's last STEADY_WINDOW:
    ``|dE/dt| / mean(E)`` of a straight line fitted there."""
    energy, t = kinetic_energy(ds), ds.time.values
    last = t >= t[-1] - STEADY_WINDOW - 1e-9
    slope = np.polyfit(t[last], energy[last], 1)[0]
    return abs(slope) / energy[last].mean()


def centrelines(frame, re: int) -> dict:
    """Ghia's interior points and the interpolated ``u(0.5, y)`` and ``v(x, 0.5)``."""
    y, u_ref = ghia(U_TABLE, re)
    x, v_ref = ghia(V_TABLE, re)
    iy, ix = (y > 0) & (y < 1), (x > 0) & (x < 1)
    y, u_ref, x, v_ref = y[iy], u_ref[iy], x[ix], v_ref[ix]
    u = velocity_gradient_at(np.c_[np.full(len(y), 0.5), y], frame,
                             include_boundary=True).velocity.values[:, 0] / U_LID
    v = velocity_gradient_at(np.c_[x, np.full(len(x), 0.5)], frame,
                             include_boundary=True).velocity.values[:, 1] / U_LID
    du, dv = np.abs(u - u_ref), np.abs(v - v_ref)
    return {"y": y, "u": u, "u_ref": u_ref, "x": x, "v": v, "v_ref": v_ref,
            "u_err": du.max(), "v_err": dv.max(), "u_at": y[du.argmax()],
            "v_at": x[dv.argmax()]}


def dense_centrelines(frame, n: int = 101) -> dict:
    """``u(0.5, y)`` and ``v(x, 0.5)`` on ``n`` points across the cavity, for the figure."""
    s = np.linspace(0.0, 1.0, n)
    u = velocity_gradient_at(np.c_[np.full(n, 0.5), s], frame,
                             include_boundary=True).velocity.values[:, 0]
    v = velocity_gradient_at(np.c_[s, np.full(n, 0.5)], frame,
                             include_boundary=True).velocity.values[:, 1]
    return {"s": s, "u": u / U_LID, "v": v / U_LID}


def figure(results: dict, re: int, path: Path) -> None:
    """u(y) on x = 0.5 and v(x) on y = 0.5, one line per resolution, Ghia's points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_u, ax_v) = plt.subplots(1, 2, figsize=(10, 4.6))
    y, u_ref = ghia(U_TABLE, re)
    x, v_ref = ghia(V_TABLE, re)
    for nx, (_, dense) in sorted(results.items()):
        ax_u.plot(dense["u"], dense["s"], label=f"SPH, nx = {nx}")
        ax_v.plot(dense["s"], dense["v"], label=f"SPH, nx = {nx}")
    ax_u.plot(u_ref, y, "ko", mfc="none", label="Ghia et al. (1982), Table I")
    ax_v.plot(x, v_ref, "ko", mfc="none", label="Ghia et al. (1982), Table II")
    ax_u.set(xlabel="u / U_lid [-] on x = 0.5 L", ylabel="y / L [-]",
             title=f"Vertical centreline, Re = {re}")
    ax_v.set(xlabel="x / L [-]", ylabel="v / U_lid [-] on y = 0.5 L",
             title=f"Horizontal centreline, Re = {re}")
    for ax in (ax_u, ax_v):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(nx: int, ds, points: dict) -> str:
    """One row of the ladder."""
    rate = steady_rate(ds)
    flag = "" if rate < STEADY_RATE else "  not steady"
    worst = max(points["u_err"], points["v_err"])
    return (f"{nx:>5} {ds.sizes['particle']:>9,} {float(ds.time.values[-1]):>6g} "
            f"{rate:>10.2e} {points['u_err']:>9.2%} {points['u_at']:>7.4f} "
            f"{points['v_err']:>9.2%} {points['v_at']:>7.4f} {worst:>9.2%}{flag}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nx", type=int, nargs="+", default=[15, 20, 25, 30, 35])
    parser.add_argument("--re", type=int, default=100, choices=(100, 400, 1000))
    parser.add_argument("--end-time", type=float, default=10.0)
    parser.add_argument("--histories", type=Path, default=None,
                        help="folder that keeps the runs (and reuses those it holds)")
    parser.add_argument("--figure", type=Path,
                        default=ROOT / "docs" / "figures" / "lid_driven_cavity_re100.png")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    print(f"# Lid-driven cavity, Re = {args.re}, to t = {args.end_time:g} L/U, "
          f"{args.threads} threads, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.histories or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        results, rows = {}, []
        for nx in args.nx:
            ds = open_history(run_history(nx, args.re, args.end_time, folder, args.threads))
            frame = ds.isel(time=-1).load()
            points = centrelines(frame, args.re)
            results[nx] = (points, dense_centrelines(frame))
            rows.append(report(nx, ds, points))
            ds.close()
    print(f"{'nx':>5} {'particles':>9} {'t':>6} {'dE/dt / E':>10} {'max du':>9} {'at y':>7} "
          f"{'max dv':>9} {'at x':>7} {'max':>9}   (errors: fraction of U_lid, Ghia's "
          "interior rows)")
    print("\n".join(rows))
    figure(results, args.re, args.figure)
    print(f"# figure: {args.figure}")


if __name__ == "__main__":
    main()
