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


def figure(rows, case, path, which="error"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = _ok(rows, case, which)
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=90)
    groups = sorted({group_of(p) for p in points})
    colours = plt.get_cmap("tab10" if len(groups) <= 10 else "tab20")
    for k, g in enumerate(groups):
        mine = [p for p in points if group_of(p) == g]
        marker = "s" if mine[0]["code"] == "pysph" else "o"
        ax.scatter([p["_wall"] for p in mine], [p["_err"] for p in mine], marker=marker,
                   s=28, color=colours(k % colours.N), label=g, alpha=0.85)
    for p in points if len(points) <= 40 else []:  # the size of each run, beside it
        ax.annotate(size_of(p).split()[-1], (p["_wall"], p["_err"]), fontsize=5,
                    xytext=(2, 2), textcoords="offset points", alpha=0.7)
    for code, style in (("flowstruct", "k-"), ("pysph", "r--")):
        front = pareto([p for p in points if p["code"] == code])
        if front:
            ax.step([p["_wall"] for p in front], [p["_err"] for p in front], style,
                    where="post", lw=1.2, label=f"Pareto front ({code})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    timed = "; ".join(sorted({p["timed"] for p in points}))
    ax.set_xlabel(f"wall seconds ({timed})"[:90], fontsize=8)
    ax.set_ylabel(points[0]["_measure"][:60])
    threads = sorted({p["threads"] for p in points})
    ax.set_title(f"{case}: error against wall time (threads {', '.join(threads)})",
                 fontsize=10)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=6, loc="best", ncol=2 if len(groups) > 6 else 1)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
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


def report(rows, fig_dir):
    from collections import Counter

    threads = Counter(r["threads"] for r in rows if r.get("threads"))
    if threads:  # the run's --threads is the base: only other thread counts name a group
        BASE["threads"] = threads.most_common(1)[0][0]
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    cases = sorted({r["case"] for r in rows if r["case"] != "dam_break_3d_throughput"})
    for case in cases:
        path = figure(rows, case, fig_dir / f"speed_accuracy_{case}.png")
        if case == "taylor_green":  # PySPH's second measure, the max-speed error
            figure(rows, case, fig_dir / f"speed_accuracy_{case}_linf.png", "error2")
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
