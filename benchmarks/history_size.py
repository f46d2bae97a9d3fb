"""Measure a history's size and write cost for each layout and storage option.

Runs ``dam_break_3d`` (default: the README's spacing 0.08 m, end_time 0.4 s, the scene's
output interval) with the solver's defaults, or takes an existing history (``--history``,
with its ``--summary-json`` for the step time). Then writes its frames again with each
layout ("frames", "compact") and storage option and reports, per option:

- bytes per particle-frame and per *fluid* particle-frame (the file size over frames x
  particles, and over frames x fluid particles);
- write time per frame (median, the per-frame sync included) and that time as a share of
  the stepping time between two frames (step time x steps per frame, from the run's
  summary): the **output cost**.

The load average is printed too: the machine is shared, and both times move with it.
``--legacy FILE`` adds the size of a history written by the previous writer (per-particle
``time``, walls in every frame, no compression) for comparison. Results: data_schema.md,
*Storage*.

    python benchmarks/history_size.py [--spacing 0.08] [--end-time 0.4] [--out DIR]
    python benchmarks/history_size.py --history run.nc --summary-json run.json
"""

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import netCDF4
import numpy as np

from solver.core import layout, schema
from solver.core.history import HistoryWriter

#: (label, HistoryWriter options). "default" is what the solver writes.
OPTIONS = (
    ("frames, no compression", {"layout": "frames", "compression": None}),
    ("frames + zlib + shuffle", {"layout": "frames"}),
    ("frames + zstd + shuffle", {"layout": "frames", "compression": "zstd"}),
    ("frames + zlib, output.precision float32", {"layout": "frames",
                                                 "field_dtype": "float32"}),
    ("compact, no compression", {"layout": "compact", "compression": None}),
    ("compact + zlib + shuffle (default)", {"layout": "compact"}),
    ("compact + zstd + shuffle", {"layout": "compact", "compression": "zstd"}),
    ("compact + zlib, output.precision float32", {"layout": "compact",
                                                  "field_dtype": "float32"}),
)


def run_scene(directory, spacing, end_time):
    """Run dam_break_3d with the solver's defaults; (history path, summary path)."""
    import solver
    from solver.scene import load_scene

    scene = load_scene("dam_break_3d", overrides={"spacing": spacing, "end_time": end_time})
    out, summary = Path(directory) / "dam_break_3d.nc", Path(directory) / "summary.json"
    solver.run(scene, out, progress=False, summary_json=summary, overwrite=True)
    return out, summary


def read_history(path):
    """Every frame of ``path`` (either layout) and its per-particle variables."""
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)
        dimension = int(nc.getncattr("dimension"))
        frames = [layout.read_frame(nc, k, dimension)
                  for k in range(nc.dimensions[schema.OBS_DIM].size)]
        attrs = {name: nc.getncattr(name) for name in nc.ncattrs()
                 if name in schema.ATTRIBUTES_BY_NAME and name not in _WRITER_ATTRS}
        particles = {name: nc[name][:] for name in ("trajectory", "mass", "kind")}
        if "parent" in nc.variables:
            particles["parent"] = nc["parent"][:]
    return dimension, frames, attrs, particles


# Written by the writer itself, not given to it.
_WRITER_ATTRS = ("Conventions", "featureType", "title", "source", "history", "static_kinds",
                 "output_precision")


def write_with(path, history, options):
    """Write ``history`` with the writer ``options``; the per-frame write times [s]."""
    dimension, frames, attrs, particles = history
    options = {"static_kinds": schema.STATIC_KINDS, **options}
    times = []
    with HistoryWriter(path, particle_id=particles["trajectory"], mass=particles["mass"],
                       kind=particles["kind"], dimension=dimension, attrs=attrs,
                       parent=particles.get("parent"), **options) as writer:
        for frame in frames:
            start = time.perf_counter()
            writer.write_frame(frame.time, frame.position, frame.velocity, frame.density,
                               frame.pressure, exists=frame.exists)
            times.append(time.perf_counter() - start)
    return times


def seconds_between_frames(summary_path, n_frames):
    """Stepping time between two frames [s] and the step time [s], from a run summary."""
    summary = json.loads(Path(summary_path).read_text())
    step = summary["stepping_seconds"] / summary["steps"]
    return step * summary["steps"] / max(n_frames - 1, 1), step


def report(history, summary_path, legacy, directory):
    _, frames, _, particles = history
    n_frames, n = len(frames), particles["kind"].size
    n_fluid = int(np.sum(particles["kind"] == schema.KIND_FLUID))
    between, step = seconds_between_frames(summary_path, n_frames)
    print(f"{n_frames} frames, {n} particles ({n_fluid} fluid); step {step * 1e3:.1f} ms, "
          f"{between:.2f} s of stepping between frames; load {os.getloadavg()[0]:.1f}")
    print(f"{'layout and option':45s} {'B/pf':>7s} {'B/fluid-pf':>11s} {'ms/frame':>9s} {'cost':>7s}")
    if legacy is not None:
        size = os.path.getsize(legacy)
        print(f"{'legacy layout (' + Path(legacy).name + ')':45s} {size / (n_frames * n):7.1f} "
              f"{size / (n_frames * n_fluid):11.1f}")
    for label, options in OPTIONS:
        path = Path(directory) / "option.nc"
        per_frame = statistics.median(write_with(path, history, options))
        size = os.path.getsize(path)
        print(f"{label:45s} {size / (n_frames * n):7.2f} {size / (n_frames * n_fluid):11.2f} "
              f"{per_frame * 1e3:9.1f} {100 * per_frame / between:6.2f}%")
        if options in ({}, {"layout": "compact"}):  # where the bytes go
            print("    " + per_variable(path, n_frames * n_fluid))
        path.unlink()


def per_variable(path, fluid_particle_frames):
    """Each variable's stored bytes per fluid particle-frame (HDF5 storage sizes)."""
    import h5py

    with h5py.File(path, "r") as f:
        sizes = {name: f[name].id.get_storage_size() for name in f
                 if isinstance(f[name], h5py.Dataset)}
    return ", ".join(f"{name} {size / fluid_particle_frames:.2f}"
                     for name, size in sorted(sizes.items(), key=lambda item: -item[1]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spacing", type=float, default=0.08)
    parser.add_argument("--end-time", type=float, default=0.4)
    parser.add_argument("--history", help="an existing history instead of a run")
    parser.add_argument("--summary-json", help="the run summary of --history")
    parser.add_argument("--legacy", help="a history of the previous layout, for its size")
    parser.add_argument("--out", help="directory for the files (default: a temporary one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        directory = args.out or scratch
        if args.history:
            history_path, summary_path = args.history, args.summary_json
        else:
            history_path, summary_path = run_scene(directory, args.spacing, args.end_time)
        report(read_history(history_path), summary_path, args.legacy, directory)


if __name__ == "__main__":
    main()
