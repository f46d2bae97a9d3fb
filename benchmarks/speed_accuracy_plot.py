"""Figures and summaries of benchmarks/speed_accuracy.py's CSV.

One figure per case (``speed_accuracy_<case>.png``): the primary error against wall time,
log-log, each code's Pareto front (the runs no other run beats on both error and time) as
a step line; our runs as circles coloured by what differs from the base setting, PySPH's as
squares. Printed: each case's front, and the Taylor-Green verdict (does some run of ours
reach PySPH's most accurate error in no more wall time).
"""

from __future__ import annotations

import csv
from pathlib import Path

#: Knobs whose value, when not the base one, names a run's group in the figures.
BASE = {"neighbours": "", "kernel": "wendland_c2", "precision": "float64", "scheme": "paper",
        "cfl": "", "c_s": "", "threads": "2", "backend": ""}
#: A case's base numerics.scheme where it is not "paper" (speed_accuracy_plan.BASE_SCHEME).
BASE_SCHEME = {"taylor_green": "corrected"}


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _ok(rows, case, which="error"):
    """Finished runs of a case with a positive error ``which`` ("error", "error2")."""
    out = []
    for r in rows:
        if r["case"] != case or not str(r["status"]).startswith("ok"):
            continue
        try:
            err, wall = float(r[which]), float(r["wall_seconds"])
        except (TypeError, ValueError):
            continue
        if err > 0 and wall > 0:
            out.append({**r, "_err": err, "_wall": wall,
                        "_measure": r[f"{which}_measure"]})
    return out


def pareto(points):
    """The runs not beaten on both wall time and error, fastest first."""
    front, best = [], float("inf")
    for p in sorted(points, key=lambda p: (p["_wall"], p["_err"])):
        if p["_err"] < best:
            front.append(p)
            best = p["_err"]
    return front


def group_of(r):
    """What a run changes from its case's base setting, as a short label."""
    case = r["case"]
    if case.startswith("vgt"):
        nb = f", {float(r['neighbours']):g} nb" if r["neighbours"] else ""
        return f"{r['vgt_method']}, eps_A {float(r['eps_A']):g}{nb}"
    if case == "ftle":
        return f"{r['arrangement']}, {r['neighbours']} nb"
    if r["code"] == "pysph":
        return f"PySPH {r['scheme']}"
    base = {**BASE, "scheme": BASE_SCHEME.get(case, "paper")}
    changed = [f"{k} {r[k]}" for k, v in base.items()
               if str(r.get(k, "")) not in ("", v) and k != "neighbours"]
    if r["neighbours"] and case != "dam_break_3d_throughput":
        changed.append(f"{float(r['neighbours']):g} nb")
    return ", ".join(changed) or "base"


def size_of(r):
    for key in ("nx", "a_over_dx", "depth_over_dx", "rc_over_dx", "spacing"):
        if r.get(key):
            return f"{key} {r[key]}"
    return ""


#: Readable axis names of each case's errors ("error", "error2"), with their units; the
#: CSV's measure names (code identifiers) are the fallback.
MEASURES = {
    "taylor_green": ("speed error, L1, worst time (PySPH's l1) [-]",
                     "max-speed error, worst time (PySPH's linf) [-]"),
    "dam_break": (r"front position error, max $|\Delta Z|$ [column widths $a$]",
                  r"front position error, RMS $\Delta Z$ [column widths $a$]"),
    "still_water": (r"pressure RMS error / $\rho_0 g H$, last frame [-]",
                    r"pressure max error / $\rho_0 g H$, last frame [-]"),
    "vgt_2d": (r"VGT RMS error / max$|A|$ [-]", None),
    "vgt_3d": (r"VGT RMS error / max$|A|$ [-]", None),
    "ftle": ("median FTLE error / max FTLE [-]", "90th-percentile FTLE error / max FTLE [-]"),
    "test_case_1": ("Q-R PDF total variation vs the finest spacing [-]", None),
}
#: Each case's title.
TITLES = {
    "taylor_green": "Taylor-Green vortex (2D)",
    "dam_break": "dam break (2D) against Martin & Moyce",
    "still_water": "still water (hydrostatic tank, 2D)",
    "vgt_2d": "VGT estimate, 2D (Lamb-Oseen vortex)",
    "vgt_3d": "VGT estimate, 3D (Burgers vortex)",
    "ftle": "FTLE (double gyre)",
    "test_case_1": "Test Case I (Q-R PDF against spacing)",
}
#: What the wall time of a run covers, in words.
TIMED = {
    "solver.run": "the run",
    "whole command (python -m ...)": "the whole command",
    "PySPH's 'Run took' (steps only)": "the steps",
    "advect + ftle_from_flow_map": "advection and FTLE",
    "solver.run + velocity_gradient + qr_pdf": "run, VGT and Q-R PDF",
    "velocity_gradient (+ smooth_vgt)": "VGT estimate and smoothing",
    "the steps after a warm step": "the steps after a warm-up step",
}
#: A group's words (:func:`group_of`), part by part.
WORDS = {"base": "base setting", "threads 1": "1 thread", "backend cuda": "CUDA backend",
         "precision float32": "float32", "kernel cubic_spline": "cubic spline kernel",
         "scheme paper": "paper scheme", "scheme corrected": "corrected scheme",
         "scheme delta": "delta-SPH scheme", "sph": "SPH VGT (eq. 27)",
         "corrected": "corrected VGT"}


def readable(group):
    """A group's legend entry: ``"c_s 15.0, threads 1"`` -> ``"c_s = 15 m/s, 1 thread"``."""
    parts = []
    for part in group.split(", "):
        key, _, value = part.rpartition(" ")
        if part in WORDS:
            parts.append(WORDS[part])
        elif part.startswith("PySPH "):
            parts.append(f"PySPH {part.split()[1].upper()}")
        elif value == "nb":
            parts.append(f"{key} neighbours")
        elif key == "c_s":
            parts.append(f"$c_s$ = {float(value):g} m/s")
        elif key == "cfl":
            parts.append(f"CFL {value}")
        elif key == "eps_A":
            parts.append(f"$\\varepsilon_A$ = {value}")
        elif key == "threads":
            parts.append(f"{value} threads")
        else:
            parts.append(part)
    return ", ".join(parts)


def _log_ticks(axis, values):
    """Decades only where the data span two or more; 1-2-5 steps within a narrower span
    (matplotlib would label every minor tick there, and they overlap). Plain numbers."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    lo, hi = min(values), max(values)
    subs = (1.0,) if hi / lo >= 100 else (1.0, 2.0, 5.0)
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _scatter(ax, points, colours):
    """Each group's runs, circles (ours) or squares (PySPH); the size beside each run."""
    groups = sorted({group_of(p) for p in points})
    for k, g in enumerate(groups):
        mine = [p for p in points if group_of(p) == g]
        marker = "s" if mine[0]["code"] == "pysph" else "o"
        ax.scatter([p["_wall"] for p in mine], [p["_err"] for p in mine], marker=marker,
                   s=26, color=colours(k % colours.N), label=readable(g), alpha=0.85,
                   zorder=3)
    for p in points if len(points) <= 40 else []:  # the size of each run, beside it
        ax.annotate(size_of(p).split()[-1], (p["_wall"], p["_err"]), fontsize=6,
                    xytext=(3, 2), textcoords="offset points", alpha=0.7)
    return len(groups)


#: The size of a run (:func:`size_of`'s key), as the number beside each point says it.
SIZES = {"nx": "nx, particles across", "a_over_dx": "a / dx", "depth_over_dx": "H / dx",
         "rc_over_dx": "r_c / dx", "spacing": "spacing [m]"}


def _legend_title(points):
    """"runs", and what the number beside each point is (where :func:`_scatter` writes
    one)."""
    keys = sorted({size_of(p).split()[0] for p in points if size_of(p)})
    if len(points) > 40 or not keys:
        return "runs"
    return f"runs (beside each: {', '.join(SIZES.get(k, k) for k in keys)})"


def figure(rows, case, path, which="error"):
    """One case's error against wall time, log-log, with each code's Pareto front; a
    constrained layout with the legend outside the axes, so nothing is clipped or
    overlaps. Returns ``path``, or None where the case has no finished run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = _ok(rows, case, which)
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(8.4, 4.6), layout="constrained")
    n_groups = len({group_of(p) for p in points})
    n = _scatter(ax, points, plt.get_cmap("tab10" if n_groups <= 10 else "tab20"))
    for code, style, name in (("flowstruct", "k-", "flowstruct"), ("pysph", "r--", "PySPH")):
        front = pareto([p for p in points if p["code"] == code])
        if front:
            ax.step([p["_wall"] for p in front], [p["_err"] for p in front], style,
                    where="post", lw=1.2, label=f"Pareto front ({name})", zorder=2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    _log_ticks(ax.xaxis, [p["_wall"] for p in points])
    _log_ticks(ax.yaxis, [p["_err"] for p in points])
    timed = "; ".join(sorted({f"{'PySPH' if p['code'] == 'pysph' else 'ours'}: "
                              f"{TIMED.get(p['timed'], p['timed'])}" for p in points}))
    ax.set_xlabel(f"wall time [s] ({timed})")
    label = MEASURES.get(case, (None, None))[0 if which == "error" else 1]
    ax.set_ylabel(label or points[0]["_measure"])
    threads = ", ".join(sorted({p["threads"] for p in points}))
    # Short: a title wider than the axes would run under the legend beside them.
    ax.set_title(f"{TITLES.get(case, case)}, {threads} thread{'s' if threads != '1' else ''}")
    ax.grid(True, which="major", lw=0.4, alpha=0.5)
    ax.grid(True, which="minor", lw=0.2, alpha=0.3)
    fig.legend(loc="outside right upper", fontsize=7, ncol=2 if n > 14 else 1,
               title=_legend_title(points),
               title_fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def taylor_green_verdict(rows, which="error"):
    """PySPH's most accurate Taylor-Green run, and our cheapest run at least as accurate."""
    points = _ok(rows, "taylor_green", which)
    theirs = [p for p in points if p["code"] == "pysph"]
    ours = [p for p in points if p["code"] == "flowstruct"]
    if not theirs or not ours:
        return "Taylor-Green verdict: needs both codes' runs"
    best = min(theirs, key=lambda p: p["_err"])
    good = [p for p in ours if p["_err"] <= best["_err"]]
    head = (f"{best['_measure']}: PySPH's most accurate run: {best['scheme']} nx {best['nx']}, "
            f"error {best['_err']:.3g} in {best['_wall']:.1f} s ({best['cpu_seconds']} CPU s)")
    if not good:
        ours_best = min(ours, key=lambda p: p["_err"])
        return (f"{head}; NOT reached: our best is {ours_best['_err']:.3g} "
                f"({size_of(ours_best)}, {group_of(ours_best)}, {ours_best['_wall']:.1f} s)")
    fastest = min(good, key=lambda p: p["_wall"])
    verdict = "reached in no more wall time" if fastest["_wall"] <= best["_wall"] else \
        "reached, but only in MORE wall time"
    return (f"{head}; ours: {fastest['_err']:.3g} in {fastest['_wall']:.1f} s "
            f"({fastest['cpu_seconds']} CPU s; {size_of(fastest)}, {group_of(fastest)}): "
            f"{verdict}")


def figures(rows, fig_dir, suffix=""):
    """Every case's figure, ``fig_dir/speed_accuracy_<case><suffix>.png`` (Taylor-Green's
    max-speed error too: ``..._taylor_green<suffix>_linf.png``); {case: path or None}."""
    from collections import Counter

    threads = Counter(r["threads"] for r in rows if r.get("threads"))
    if threads:  # the run's --threads is the base: only other thread counts name a group
        BASE["threads"] = threads.most_common(1)[0][0]
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    cases = sorted({r["case"] for r in rows if r["case"] != "dam_break_3d_throughput"})
    paths = {}
    for case in cases:
        paths[case] = figure(rows, case, fig_dir / f"speed_accuracy_{case}{suffix}.png")
        if case == "taylor_green":  # PySPH's second measure, the max-speed error
            figure(rows, case, fig_dir / f"speed_accuracy_{case}{suffix}_linf.png", "error2")
    return paths


def report(rows, fig_dir):
    paths = figures(rows, fig_dir)
    for case, path in paths.items():
        front = pareto(_ok(rows, case))
        print(f"## {case}: {path or 'no figure (no finished run)'}")
        for p in front:
            print(f"   front: {p['code']:10s} {size_of(p):18s} {group_of(p):32s} "
                  f"error {p['_err']:.3g}  wall {p['_wall']:.2f} s  peak {p['peak_mb']} MB")
    print(taylor_green_verdict(rows))
    print(taylor_green_verdict(rows, "error2"))
    for r in rows:
        if r["case"] == "dam_break_3d_throughput":
            print(f"## throughput {r['code']}: {r['status']}, particles {r['particles']} "
                  f"(fluid {r['fluid_particles']}), {r['particle_steps_per_second']} "
                  f"particle-steps/s")
