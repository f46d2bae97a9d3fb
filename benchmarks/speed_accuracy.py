"""Speed against accuracy: every case with a known answer, by knob, with PySPH side by side.

Run by hand (not a test)::

    python benchmarks/speed_accuracy.py --quick --out /tmp/sa --pysph .baselines/pysph-venv/bin/python
    python benchmarks/speed_accuracy.py --out /tmp/sa_full --pysph ...       # ~40 min, 2 idle cores
    python benchmarks/speed_accuracy.py --figures-only /tmp/sa/speed_accuracy.csv --figures docs/figures

``--quick`` runs the same cases through the same code as the full mode, only at smaller
sizes and with fewer knob values (:mod:`speed_accuracy_plan`). Each run is one child
process (``--child``), so its peak resident memory (``peak_mb``) is its own; what its
``wall_seconds`` times is named in the ``timed`` column: ``solver.run`` (set-up and numba's
cache load included) for our solver cases, the whole ``python -m pysph.examples...``
command for PySPH's Taylor-Green (run once untimed per scheme first, so that its generated
code is compiled and cached), the analysis calls after a warm-up call for VGT and FTLE.

Writes ``DIR/speed_accuracy.csv`` (one row per run; :data:`COLUMNS`), then the figures
(``--figures``, default ``DIR``): log-log error against wall time per case, each code's
Pareto front drawn, PySPH's points as squares; and prints whether our Taylor-Green front
reaches PySPH's most accurate run in no more wall time.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: The CSV columns: who and what ran, the knobs, the errors (each with its measure named),
#: the cost, and the machine's state when the run started.
COLUMNS = ["code", "case", "status", "note", "mode", "nx", "spacing", "a_over_dx", "depth_over_dx",
           "rc_over_dx", "dim", "arrangement", "neighbours", "kernel", "precision", "scheme",
           "scheme_applied", "cfl", "c_s", "eps_A", "vgt_method", "ftle_dt", "end_time",
           "threads", "backend", "error", "error_measure", "error2", "error2_measure",
           "error3", "error3_measure", "wall_seconds", "timed", "peak_mb", "particles",
           "steps", "particle_steps_per_second", "fluid_particles", "cpu_seconds", "invocation", "load_1min", "started_utc"]


def _short(value):
    """A number for the progress line in 4 significant digits, exponent kept (a string
    cut to its first characters turned 3.5637e-05 into "3.56370176"); '' for none."""
    if value is None or value == "":
        return ""
    try:
        return f"{float(value):.4g}"
    except (TypeError, ValueError):
        return str(value)


def _peak_mb():
    """Peak resident memory of this process, and of the largest command it waited for."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1024.0  # Linux: kB


def child_main(case, settings_json):
    """In the child: run each of a case's settings in turn, one JSON line per run.

    Runs go smallest first, so a run's ``peak_mb`` (this process's peak so far) is its own
    unless an earlier, larger run of the same case set it; a failed run is a row saying why.
    """
    sys.path.insert(0, str(HERE))
    from speed_accuracy_cases import CASES

    for settings in json.loads(settings_json):
        cpu0 = _cpu_seconds()
        with tempfile.TemporaryDirectory(prefix="sa_") as workdir:
            try:
                result = {**CASES[case](settings, settings.get("keep_dir") or workdir),
                          "status": "ok"}
            except Exception as err:  # noqa: BLE001 - every failure becomes a CSV row
                # e.g. solver.SimulationError (a run going unstable): error NaN, and why.
                result = {"status": f"failed: {type(err).__name__}", "error": float("nan"),
                          "error_measure": _measure_of(case),
                          "note": f"{type(err).__name__}: {' '.join(str(err).split())[:300]}"}
        result.setdefault("peak_mb", round(_peak_mb(), 1))  # a command's own, if measured
        result["cpu_seconds"] = round(_cpu_seconds() - cpu0, 2)
        print(json.dumps(result), flush=True)


def _measure_of(case):
    """The primary error measure a case names (for a failed run's NaN)."""
    return {"taylor_green": "l1_speed_max_t (PySPH's l1)",
            "dam_break": "front_max_abs_dZ (Martin & Moyce table 2, units of a)",
            "still_water": "pressure_rms_vs_hydrostatic / (rho0 g H), last frame"}.get(case, "")


def _cpu_seconds():
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _row_head(case, settings):
    load = os.getloadavg()[0]
    started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {**settings, "case": settings.get("case_label", case), "load_1min": round(load, 2),
            "started_utc": started}


def run_group_in_child(case, group, timeout, on_row):
    """One case's runs in one child process; ``on_row`` gets each finished row."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", case, json.dumps(group)]
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.perf_counter() + timeout
    done = 0
    head = _row_head(case, group[0])
    for line in child.stdout:
        if not line.startswith("{"):
            continue
        on_row({**head, **json.loads(line)})
        done += 1
        if done < len(group):
            head = _row_head(case, group[done])
        if time.perf_counter() > deadline:
            child.kill()
            break
    child.wait()
    why = "timed out" if time.perf_counter() > deadline else \
        f"child exited {child.returncode}: {(child.stderr.read().strip().splitlines() or [''])[-1][:160]}"
    for settings in group[done:]:
        on_row({**_row_head(case, settings), "status": f"not run ({why})"})


def warm_pysph(python, schemes, threads):
    """PySPH compiles each scheme's generated code on first use: do that untimed."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    for scheme in schemes:
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([python, "-m", "pysph.examples.taylor_green", "--openmp",
                            "--scheme", scheme, "--nx", "10", "--tf", "0.01", "-d", d,
                            "--disable-output"], env=env, capture_output=True, check=False)


def fill_test_case_1_errors(rows):
    """Each Test Case I PDF's distance from the finest spacing's (of the same analysis)."""
    import numpy as np

    sys.path.insert(0, str(HERE))
    from speed_accuracy_cases import pdf_distance

    done = [r for r in rows if r["case"] == "test_case_1" and r["status"] == "ok"]
    for r in done:
        peers = [p for p in done if (p["vgt_method"], p["eps_A"]) == (r["vgt_method"],
                                                                     r["eps_A"])]
        finest = min(peers, key=lambda p: float(p["spacing"]))
        if finest is r:
            r["status"] = "ok (reference: the finest spacing)"
            continue
        r["error"] = pdf_distance(np.load(r["pdf_path"]), np.load(finest["pdf_path"]))
        r["error_measure"] += f" (spacing {finest['spacing']})"


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row.get(k, "") for k in COLUMNS})


def machine_line():
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} CPUs visible, {platform.system()} {platform.release()}"


def _same_fluid_count_as_pysph(settings, rows):
    """Our throughput run at the fluid particle count of PySPH's run before it."""
    theirs = [r for r in rows if r["case"] == settings["case_label"] and r["code"] == "pysph"
              and r["status"] == "ok" and r.get("fluid_particles")]
    if not theirs:
        return {**settings, "skip": "skipped: PySPH's fluid particle count is unknown"}
    return {**settings, "fluid_particles": theirs[-1]["fluid_particles"]}


def _groups(plan):
    """Consecutive runs of one case (one figure) share a child process."""
    groups = []
    for case, settings in plan:
        key = (case, settings.get("case_label", case), settings["code"])
        if groups and groups[-1][0] == key:
            groups[-1][1].append(settings)
        else:
            groups.append((key, [settings]))
    return [(key[0], group) for key, group in groups]


def run_plan(plan, out_dir, args):
    """Every planned run in order; the CSV is rewritten after each (a killed run keeps them)."""
    rows = []
    csv_path = out_dir / "speed_accuracy.csv"
    t_start = time.perf_counter()
    mode = "quick" if args.quick else "full"
    invocation = " ".join(a for a in sys.argv[1:] if not a.startswith("/"))

    def on_row(row):
        rows.append(row)
        print(f"[{time.perf_counter() - t_start:7.1f} s] {len(rows)}/{len(plan)} {row['code']} "
              f"{row['case']} {row['status']} error={_short(row.get('error'))} "
              f"wall={_short(row.get('wall_seconds'))}", flush=True)
        write_csv(rows, csv_path)

    for k, (case, group) in enumerate(_groups(plan)):
        group = [{**s, "mode": mode, "invocation": invocation} for s in group]
        if case == "test_case_1":
            for j, s in enumerate(group):
                s["keep_dir"] = str(out_dir / f"tc1_{k}_{j}")
                Path(s["keep_dir"]).mkdir(parents=True, exist_ok=True)
        group = [_same_fluid_count_as_pysph(s, rows) if s.get("fluid_particles") == "pysph"
                 else s for s in group]
        for s in [s for s in group if "skip" in s]:
            on_row({**_row_head(case, s), "status": s["skip"]})
        group = [s for s in group if "skip" not in s]
        if group:
            run_group_in_child(case, group, args.run_timeout, on_row)
    fill_test_case_1_errors(rows)
    write_csv(rows, csv_path)
    return rows, time.perf_counter() - t_start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="small sizes, few knob values (at most ~15 min on 2 cores)")
    parser.add_argument("--out", type=Path, help="directory for speed_accuracy.csv")
    parser.add_argument("--pysph", metavar="PYTHON", help="python of a PySPH 1.0b2 venv")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--cases", nargs="+", help="run only these cases")
    parser.add_argument("--schemes", nargs="+", default=["paper", "delta", "corrected"],
                        help="numerics.scheme values (default: paper delta corrected); each "
                             "case's base is its scene's (speed_accuracy_plan.BASE_SCHEME)")
    parser.add_argument("--tg-nx", type=int, nargs="+",
                        help="our Taylor-Green resolutions instead of the mode's")
    parser.add_argument("--run-timeout", type=float, default=3600.0)
    parser.add_argument("--figures", type=Path, help="figure directory (default: --out)")
    parser.add_argument("--figures-only", type=Path, metavar="CSV",
                        help="only redraw the figures of an existing CSV")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child_main(*args.child)
        return 0
    sys.path.insert(0, str(HERE))
    import speed_accuracy_plot as plot
    from speed_accuracy_plan import make_plan

    if args.figures_only:
        plot.report(plot.read_rows(args.figures_only), args.figures or args.figures_only.parent)
        return 0
    if args.out is None:
        parser.error("--out DIR is required")
    args.out.mkdir(parents=True, exist_ok=True)
    plan = make_plan(args)
    print(f"# speed_accuracy {'--quick' if args.quick else 'full'}: {len(plan)} runs; "
          f"{machine_line()}; load {' '.join(f'{x:.2f}' for x in os.getloadavg())}",
          flush=True)
    if args.pysph and any(c == "pysph_taylor_green" for c, _ in plan):
        t0 = time.perf_counter()
        warm_pysph(args.pysph, sorted({s["scheme"] for c, s in plan
                                       if c == "pysph_taylor_green"}), args.threads)
        print(f"# PySPH warm-up (compile and cache, untimed): {time.perf_counter() - t0:.0f} s")
    _, seconds = run_plan(plan, args.out, args)
    print(f"# {len(plan)} runs in {seconds:.0f} s -> {args.out / 'speed_accuracy.csv'}; "
          f"load now {os.getloadavg()[0]:.2f}")
    plot.report(plot.read_rows(args.out / "speed_accuracy.csv"), args.figures or args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
