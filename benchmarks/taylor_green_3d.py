"""The 3D Taylor-Green vortex at Re = 1600 against the spectral DNS: -dE/dt, and the Q-R PDF.

Run by hand::

    python benchmarks/taylor_green_3d.py                     # 32^3 to t = 20 (long on a CPU)
    python benchmarks/taylor_green_3d.py --nx 16 --figure tgv3d_16.png
    python benchmarks/taylor_green_3d.py --history run.nc    # analyse a run made before, e.g.
        # python -m solver run taylor_green_3d --set spacing=0.39269908169872414 --out run.nc

It runs the bundled ``taylor_green_3d`` scene (spacing ``2 pi / nx``; ``U = L = rho0 = 1``,
``nu = 1/1600``, the corrected scheme) to ``--end-time`` (20) and reads its history:

* **E(t)**, the kinetic energy per unit mass: the history's per-frame ``kinetic_energy``
  (``sum_a m_a |v_a|^2 / 2``, solver/run_energy.py) over the fluid's mass, i.e. the
  mass-weighted mean of ``|v|^2/2``; the DNS's ``E_k`` is the volume mean (0.125 at t = 0);
* **-dE/dt** by central differences of E over the output frames (one-sided at the ends),
  and, for comparison, the rate of the energy budget's ``dissipated_energy`` (the work of
  the viscous and shifting terms, per unit mass);
* **the dissipation peak**: the largest -dE/dt, its time refined by a parabola through the
  largest frame and its neighbours, against the DNS's (eps = 0.012858 at t = 8.97, in the
  reference file's header): the relative height error and the time error;
* **the Q-R joint PDF** of the normalised VGT (docs/method.md §4, eq. 29;
  :func:`flowstruct.velocity_gradient` with the corrected gradient, periodic images) of
  the frame nearest the SPH peak, with the incompressible invariants (eq. 14;
  ``P = tr A / |A|`` stays below a few per cent at Mach 0.1), and its quadrant
  fractions: by the signs of Q and R, and by Delta = 0 and R = 0 (the four topologies of
  Chong, Perry & Cantwell 1990: stable focus/stretching ``Delta > 0, R < 0``, unstable
  focus/compressing ``Delta > 0, R > 0``, stable node/saddle/saddle ``Delta < 0, R < 0``,
  unstable node/saddle/saddle ``Delta < 0, R > 0``), with the share of samples near each
  branch of Delta = 0 (the Vieillefosse tail lies along the right one, R > 0);
* **the mean flow in the Q-R plane**: the mean (dR/dt, dQ/dt) of the particles in each
  quadrant, following each particle from the frame before the peak to the one after
  (:func:`qr_drift`; coarse: the output interval, 0.5, is longer than the Kolmogorov
  time of the DNS, ~0.2).

The DNS of isotropic turbulence (Ooi, Martin, Soria & Chong 1999, J. Fluid Mech. 381,
141-174) gives the "teardrop": most samples in the stable-focus/stretching and the
unstable-node/saddle/saddle sectors, the PDF elongated along the right Delta = 0 branch,
and a mean flow that turns clockwise about the origin (SFS -> UFC -> the right branch ->
SN/S/S).

One figure (``--figure``): -dE/dt against t for SPH (both estimates) and the DNS, and the
Q-R PDF with the Delta = 0 curve. The measured results are in docs/validation.md ("3D
Taylor-Green vortex, Re = 1600").
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import solver
from solver.core.schema import KIND_FLUID
from flowstruct import invariants, normalise_vgt, open_history, qr_pdf, velocity_gradient

ROOT = Path(__file__).resolve().parents[1]
DNS = ROOT / "tests" / "data" / "reference" / "tgv3d_re1600_spectral512_hiocfd.csv"
#: Half-width of the band around a Delta = 0 branch, as a fraction of the branch's |Q|.
BRANCH_BAND = 0.25


def read_dns(path=DNS):
    """(t, E_k, eps) of the spectral DNS (the reference file's header gives its source)."""
    rows = [line for line in Path(path).read_text().splitlines()
            if line and not line.startswith("#")]
    data = np.array([[float(v) for v in line.split(",")[:3]] for line in rows[1:]])
    return data[:, 0], data[:, 1], data[:, 2]


def peak(t, rate):
    """(height, time) of the largest ``rate``: a parabola through the largest sample and its
    two neighbours (the sample itself at either end)."""
    k = int(np.argmax(rate))
    if k == 0 or k == len(t) - 1:
        return float(rate[k]), float(t[k])
    a, b, c = np.polyfit(t[k - 1:k + 2], rate[k - 1:k + 2], 2)
    if a >= 0:
        return float(rate[k]), float(t[k])
    tp = -b / (2 * a)
    return float(np.polyval([a, b, c], tp)), float(tp)


def energy_curves(ds):
    """(t, E, -dE/dt, budget dissipation rate) per unit mass from a history's energies."""
    t = ds.time.values
    mass = float(ds.mass.where(ds.kind == KIND_FLUID).sum())
    energy = ds.kinetic_energy.values / mass
    rate = -np.gradient(energy, t)
    budget = np.gradient(ds.dissipated_energy.values / mass, t)
    return t, energy, rate, budget


def qr_frame(ds, k):
    """The normalised VGT (eq. 29) of frame ``k`` and its incompressible invariants."""
    A = normalise_vgt(velocity_gradient(ds.isel(time=k)))
    return A, invariants(A, compressible=False)


def quadrant_fractions(inv):
    """Shares of the samples by the signs of Q and R, by topology (Delta = 0 and R = 0),
    and near each branch of Delta = 0 (within ``BRANCH_BAND`` of its |Q|)."""
    q, r, d = (np.ravel(inv[name].values) for name in ("Q", "R", "Delta"))
    ok = np.isfinite(q) & np.isfinite(r) & np.isfinite(d)
    q, r, d = q[ok], r[ok], d[ok]
    by_sign = {"Q>0 R<0": (q > 0) & (r < 0), "Q>0 R>0": (q > 0) & (r > 0),
               "Q<0 R<0": (q < 0) & (r < 0), "Q<0 R>0": (q < 0) & (r > 0)}
    by_topology = {"SFS (D>0 R<0)": (d > 0) & (r < 0), "UFC (D>0 R>0)": (d > 0) & (r > 0),
                   "SN/S/S (D<0 R<0)": (d < 0) & (r < 0),
                   "UN/S/S (D<0 R>0)": (d < 0) & (r > 0)}
    branch = -np.cbrt(27.0 * r**2 / 4.0)
    near = (q < 0) & (np.abs(q - branch) <= BRANCH_BAND * np.abs(branch))
    by_branch = {"right branch (R>0)": near & (r > 0), "left branch (R<0)": near & (r < 0)}
    return {group: {name: float(np.mean(mask)) for name, mask in masks.items()}
            for group, masks in (("sign", by_sign), ("topology", by_topology),
                                 ("branch", by_branch))} | {"samples": int(q.size)}


def qr_drift(ds, k):
    """The mean Lagrangian velocity (dR/dt, dQ/dt) of the normalised invariants in each
    quadrant of the signs of Q and R at frame ``k``: central differences over frames
    ``k - 1`` and ``k + 1`` following each particle (the history keeps its order). The
    teardrop's mean flow turns clockwise in the (R, Q) plane (Ooi et al. 1999): rightward
    where Q > 0, leftward where Q < 0."""
    k = min(max(k, 1), ds.sizes["time"] - 2)
    inv = [qr_frame(ds, j)[1] for j in (k - 1, k, k + 1)]
    dt = float(ds.time[k + 1] - ds.time[k - 1])
    q, r = inv[1]["Q"].values, inv[1]["R"].values
    dq = (inv[2]["Q"].values - inv[0]["Q"].values) / dt
    dr = (inv[2]["R"].values - inv[0]["R"].values) / dt
    ok = np.isfinite(q) & np.isfinite(r) & np.isfinite(dq) & np.isfinite(dr)
    drift = {}
    for name, mask in (("Q>0 R<0", (q > 0) & (r < 0)), ("Q>0 R>0", (q > 0) & (r > 0)),
                       ("Q<0 R>0", (q < 0) & (r > 0)), ("Q<0 R<0", (q < 0) & (r < 0))):
        drift[name] = (float(np.mean(dr[ok & mask])), float(np.mean(dq[ok & mask])))
    return drift


def run_scene(nx, end_time, out, threads):
    """Run ``taylor_green_3d`` at ``nx`` particles a side to ``end_time`` into ``out``."""
    scene = solver.load_scene("taylor_green_3d", spacing=2 * math.pi / nx, end_time=end_time)
    t0 = time.perf_counter()
    summary = solver.run(scene, out, progress=True, threads=threads)
    print(f"# nx = {nx}: {summary.particles['total']:,} particles, {summary.steps:,} steps, "
          f"{time.perf_counter() - t0:.0f} s wall", flush=True)


def report(label, ds):
    """Print the peak errors and the quadrant fractions of one history; return what the
    figure needs."""
    t, energy, rate, budget = energy_curves(ds)
    dns_t, _, dns_eps = read_dns()
    dns_peak, dns_time = peak(dns_t, dns_eps)
    height, when = peak(t, rate)
    print(f"{label}: E(0) = {energy[0]:.5f} (DNS 0.125), E({t[-1]:g}) = {energy[-1]:.5f} "
          f"(DNS {np.interp(t[-1], dns_t, _):.5f})")
    print(f"{label}: -dE/dt peak {height:.5f} at t = {when:.2f}; DNS {dns_peak:.5f} at "
          f"{dns_time:.2f}: height error {height / dns_peak - 1:+.1%}, time error "
          f"{when - dns_time:+.2f}" + (" (the last frame: the run ends before its peak)"
                                       if when >= t[-1] else ""))
    b_height, b_when = peak(t, budget)
    print(f"{label}: budget dissipation peak {b_height:.5f} at t = {b_when:.2f}")
    k = int(np.argmin(np.abs(t - when)))
    A, inv = qr_frame(ds, k)
    trace = np.abs(np.trace(A.values, axis1=-2, axis2=-1))
    fractions = quadrant_fractions(inv)
    print(f"{label}: Q-R PDF at t = {t[k]:g} ({fractions.pop('samples'):,} particles; "
          f"median |tr A|/|A| = {np.nanmedian(trace):.3f})")
    for group, shares in fractions.items():
        print(f"{label}:   {group:>8}: " + ", ".join(f"{n} {v:.3f}" for n, v in shares.items()))
    drift = qr_drift(ds, k)
    print(f"{label}:    drift: " + ", ".join(f"{n} (dR/dt {a:+.3f}, dQ/dt {b:+.3f})"
                                              for n, (a, b) in drift.items()))
    return t, rate, budget, inv, float(t[k])


def figure(path, curves, pdf_of):
    """-dE/dt against t (SPH per resolution and the DNS) and the Q-R PDF of the last run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flowstruct.plot import plot_qr_pdf

    fig, (ax, ax_qr) = plt.subplots(1, 2, figsize=(12, 4.8))
    dns_t, _, dns_eps = read_dns()
    ax.plot(dns_t, dns_eps, "k-", lw=2, label="spectral DNS 512$^3$ (HiOCFD C3.5)")
    for label, (t, rate, budget) in curves.items():
        line, = ax.plot(t, rate, "o-", ms=3, label=f"SPH {label}: $-dE/dt$")
        ax.plot(t, budget, "--", color=line.get_color(),
                label=f"SPH {label}: budget dissipation")
    ax.set_xlabel("time $t$ [$L/U$]")
    ax.set_ylabel("$-dE/dt$ per unit mass [$U^3/L$]")
    ax.set_xlim(0, 20)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("3D Taylor-Green vortex, Re = 1600")
    label, inv, when = pdf_of
    pdf = qr_pdf(inv, bins=30)  # a few thousand particles: coarse bins
    plot_qr_pdf(pdf, ax=ax_qr, colorbar=True)
    ax_qr.set_xlabel("$R$ of the normalised VGT [-]")
    ax_qr.set_ylabel("$Q$ of the normalised VGT [-]")
    ax_qr.set_title(f"Q-R joint PDF, SPH {label}, t = {when:g} (dissipation peak)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"# figure: {path}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nx", type=int, nargs="+", default=[32],
                        help="particles per side (each run in turn; default 32)")
    parser.add_argument("--history", nargs="+", default=[],
                        help="analyse these taylor_green_3d histories instead of running")
    parser.add_argument("--end-time", type=float, default=20.0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--figure", help="write the figure (PNG) here")
    args = parser.parse_args()
    print(f"# 3D Taylor-Green, Re = 1600; load average {os.getloadavg()[0]:.2f}")
    curves, pdf_of = {}, None
    with tempfile.TemporaryDirectory() as tmp:
        paths = list(args.history)
        for nx in ([] if args.history else args.nx):
            paths.append(os.path.join(tmp, f"tgv3d_{nx}.nc"))
            run_scene(nx, args.end_time, paths[-1], args.threads)
        for path in paths:
            ds = open_history(path)
            label = f"{round(2 * math.pi / float(ds.attrs['spacing']))}^3"
            t, rate, budget, inv, when = report(label, ds)
            curves[label] = (t, rate, budget)
            pdf_of = (label, inv, when)
        if args.figure:
            figure(args.figure, curves, pdf_of)


if __name__ == "__main__":
    main()
