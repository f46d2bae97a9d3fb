"""Regenerate every committed figure under ``docs/figures/`` from data, so none drifts.

    .venv/bin/python docs/make_figures.py                      # the speed-accuracy figures
    .venv/bin/python docs/make_figures.py --main-job out/dam_break_3d.nc   # + the README's
    .venv/bin/python docs/make_figures.py --check    # exit 1 if a committed one is stale

- ``speed_accuracy_<case>.png``: from ``docs/speed_accuracy_quick.csv`` (the quick
  benchmark);
- ``speed_accuracy_<case>_full.png``: from ``docs/speed_accuracy_full_other_cases.csv`` and
  ``docs/speed_accuracy_taylor_green_full.csv`` (the full runs), both drawn by
  ``benchmarks/speed_accuracy_plot.py`` (``docs/speed_accuracy.md`` says how the CSVs were
  measured);
- with ``--main-job HISTORY`` (the README's main job: ``flowstruct run dam_break_3d --set
  spacing=0.08``): ``main_job_flow_classes.png`` and ``main_job_qr_pdf.png``, the figures
  ``flowstruct analyse`` writes for that history (``flowstruct.plot.plot_flow_classes``,
  Fig. 9; ``flowstruct.plot.plot_qr_pdf``, Figs. 4-6 of "Flow Structure Detection with
  Smoothed Particle Hydrodynamics"), with the README's options.

Each written path is printed. The history is only read; nothing else is written.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

DOCS = Path(__file__).resolve().parent
FIGURES = DOCS / "figures"
#: (CSV in docs/, suffix of its figures' names)
SPEED_ACCURACY = [("speed_accuracy_quick.csv", ""),
                  ("speed_accuracy_full_other_cases.csv", "_full"),
                  ("speed_accuracy_taylor_green_full.csv", "_full")]
#: The README's figures: analyse's output name -> the name under docs/figures/.
MAIN_JOB = {"flow_classes_png": "main_job_flow_classes.png",
            "qr_pdf_png": "main_job_qr_pdf.png"}


def speed_accuracy_figures(out_dir=FIGURES):
    """Every speed-accuracy figure from the CSVs in docs/; the paths written."""
    sys.path.insert(0, str(DOCS.parent / "benchmarks"))
    import speed_accuracy_plot as plot

    written = []
    for name, suffix in SPEED_ACCURACY:
        rows = plot.read_rows(DOCS / name)
        for case, path in plot.figures(rows, out_dir, suffix).items():
            if path is None:
                raise SystemExit(f"error: {name}: no finished run of case {case!r}")
            written.append(path)
            linf = Path(out_dir) / f"speed_accuracy_{case}{suffix}_linf.png"
            if case == "taylor_green" and linf.exists():
                written.append(linf)
    return written


def main_job_figures(history, out_dir=FIGURES):
    """The README's figures of a main-job history: ``flowstruct analyse HISTORY``'s (the
    README's command, default options: eps_A 0.5, corrected VGT, the last frame), copied
    to their names under ``out_dir``; the paths written."""
    from flowstruct.batch.analyse import analyse_history

    with tempfile.TemporaryDirectory(prefix="make_figures_") as scratch:
        made = analyse_history(history, scratch, figures=True, progress=True)
        written = []
        for key, name in MAIN_JOB.items():
            if made.get(key) is None:
                raise SystemExit(f"error: {history}: analyse wrote no {key} (a 3D history "
                                 "is needed for the Q-R PDF)")
            target = Path(out_dir) / name
            shutil.copyfile(made[key], target)
            written.append(target)
    return written


def check() -> int:
    """0 where every committed speed-accuracy figure is what :func:`speed_accuracy_figures`
    draws now; else 1, each stale one named."""
    with tempfile.TemporaryDirectory(prefix="make_figures_") as scratch:
        stale = [Path(p).name for p in speed_accuracy_figures(Path(scratch))
                 if not (FIGURES / Path(p).name).is_file()
                 or (FIGURES / Path(p).name).read_bytes() != Path(p).read_bytes()]
    for name in stale:
        print(f"stale: docs/figures/{name} (run docs/make_figures.py)")
    return 1 if stale else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--main-job", metavar="HISTORY",
                        help="also the README's figures, from this main-job history "
                             "(out/dam_break_3d.nc of the README's first command)")
    parser.add_argument("--out-dir", default=str(FIGURES), metavar="DIR",
                        help="where the figures go (default docs/figures)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing: draw the speed-accuracy figures into a scratch "
                             "folder and exit 1 naming each one that differs from "
                             "docs/figures (byte for byte; the same matplotlib)")
    args = parser.parse_args(argv)
    if args.check:
        return check()
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.main_job is not None and not Path(args.main_job).is_file():
        parser.error(f"--main-job: no history {args.main_job}")
    written = speed_accuracy_figures(out_dir)
    if args.main_job is not None:
        written += main_job_figures(args.main_job, out_dir)
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
