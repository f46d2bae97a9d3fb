"""Reading one frame of DualSPHysics ``.bi4`` output against one frame of a solver history.

Run by hand (not a test)::

    python benchmarks/bi4_read.py                       # 1M particles, 2 frames each
    python benchmarks/bi4_read.py --particles 100000 --repeats 3

The same synthetic 3D particles (a jittered lattice in a unit cube, an ABC velocity field,
float64, stored in random id order as an evolved run stores them) are written twice, in a
temporary directory (``--dir``; deleted afterwards unless ``--keep``):

* as DualSPHysics writes them, ``data/Part_0000.bi4``, ``Part_0001.bi4`` and
  ``Part_Head.ibi4`` (float3 ``Pos``, ``Vel``, float ``Rhop``, uint ``Idp``), by the test
  writer ``tests/data/make_dualsphysics_bi4.py``;
* as a solver history (:class:`solver.core.history.HistoryWriter`, its default layout and
  zlib compression).

Timed, best of ``--repeats`` with the files in the page cache: opening
(:func:`flowstruct.open_dualsphysics` / :func:`flowstruct.open_history` with
``chunks={"time": 1}``, lazy, one frame per chunk, as the bi4 reader), then the first
load of the position, velocity, density and pressure of frame 1 from the Dataset just
opened (a fresh opening each time: xarray keeps what it has read); the first call also
compiles (or loads) the reader's numba scatters, outside the timing. The issue's target:
the ``.bi4`` frame in at most 2x the history's. Printed as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "data"))


def particles(n_particles, seed=0):
    """(ids in random order, positions, velocities, densities) for ``n_particles``."""
    m = max(2, round(n_particles ** (1 / 3)))
    dx = 1.0 / m
    axis = (np.arange(m) + 0.5) * dx
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    x = x + rng.uniform(-0.15, 0.15, x.shape) * dx
    k = 2 * np.pi
    v = np.stack([np.sin(k * x[:, 2]) + np.cos(k * x[:, 1]),
                  np.sin(k * x[:, 0]) + np.cos(k * x[:, 2]),
                  np.sin(k * x[:, 1]) + np.cos(k * x[:, 0])], -1)
    rho = 1000.0 + rng.uniform(0, 5, len(x))
    return rng.permutation(len(x)), x, v, rho, dx


def write_bi4(directory, order, x, v, rho, dx, n_frames):
    import make_dualsphysics_bi4 as bi4w

    n = len(x)
    case = {"dp": dx, "h": 1.2 * np.sqrt(3) * dx, "b": 2.0e5, "gamma": 7.0, "rho0": 1000.0,
            "mass_bound": 1000 * dx**3, "mass_fluid": 1000 * dx**3, "counts": (0, 0, 0, n)}
    os.makedirs(directory, exist_ok=True)
    bi4w.write_head(directory, case)
    for f in range(n_frames):
        bi4w.write_part(directory, f, case, time=0.01 * f, idp=order.astype(np.uint32),
                        pos=x[order] + 1e-3 * f, vel=v[order], rhop=rho[order])


def write_history(path, order, x, v, rho, dx, n_frames):
    from solver.core.history import HistoryWriter

    n = len(x)
    attrs = {
        "scene": "bi4_benchmark", "kernel": "wendland_c2", "dimension": 3, "spacing": dx,
        "smoothing_length": 1.2 * np.sqrt(3) * dx, "neighbours": 55.0, "rho0": 1000.0,
        "c_s": 20.0, "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5,
        "viscosity": 0.0, "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False, False), "domain_lower": (0.0, 0.0, 0.0),
        "domain_upper": (1.0, 1.0, 1.0), "precision": "float64", "code_version": "bench",
        "scene_toml": "",
    }
    with HistoryWriter(path, particle_id=order, mass=np.full(n, 1000 * dx**3),
                       kind=np.zeros(n, np.int8), dimension=3, attrs=attrs) as writer:
        for f in range(n_frames):
            writer.write_frame(0.01 * f, x[order] + 1e-3 * f, v[order], rho[order],
                               np.zeros(n))


def best_of(repeats, opener):
    """Best (opening, first read of frame 1) seconds over ``repeats`` fresh openings: the
    frame's first read, as a reading pass meets it (xarray caches what it has read)."""
    opened, read = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ds = opener()
        t1 = time.perf_counter()
        ds[["position", "velocity", "density", "pressure"]].isel(time=1).load()
        opened.append(t1 - t0)
        read.append(time.perf_counter() - t1)
    return min(opened), min(read)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--dir", default=None)
    parser.add_argument("--keep", action="store_true")
    args = parser.parse_args()
    import dask

    import flowstruct

    tmp = args.dir or tempfile.mkdtemp(prefix="bi4_read_")
    try:
        order, x, v, rho, dx = particles(args.particles)
        data = os.path.join(tmp, "case_out", "data")
        history = os.path.join(tmp, "history.nc")
        t0 = time.perf_counter()
        write_bi4(data, order, x, v, rho, dx, max(2, args.frames))
        t_write_bi4 = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_history(history, order, x, v, rho, dx, max(2, args.frames))
        t_write_nc = time.perf_counter() - t0
        with dask.config.set(scheduler="sync"):  # one frame: the reading itself, no pool
            def open_bi4():
                return flowstruct.open_dualsphysics(data, kernel="wendland_c2")

            def open_nc():
                return flowstruct.open_history(history, chunks={"time": 1})

            best_of(1, open_bi4), best_of(1, open_nc)  # warm the page cache and imports
            bi4_open, t_bi4 = best_of(args.repeats, open_bi4)
            nc_open, t_nc = best_of(args.repeats, open_nc)
        sizes = {"bi4_part_bytes": os.path.getsize(os.path.join(data, "Part_0001.bi4")),
                 "history_bytes": os.path.getsize(history)}
        print(json.dumps({
            "particles": len(x), "frames": max(2, args.frames), "repeats": args.repeats,
            "write_seconds": {"bi4": round(t_write_bi4, 3), "history": round(t_write_nc, 3)},
            "read_frame_seconds": {"bi4": round(t_bi4, 4), "history": round(t_nc, 4)},
            "open_seconds": {"bi4": round(bi4_open, 4), "history": round(nc_open, 4)},
            "ratio_bi4_over_history": round(t_bi4 / t_nc, 3),
            "ratio_with_opening": round((bi4_open + t_bi4) / (nc_open + t_nc), 3),
            **sizes,
        }, indent=2))
    finally:
        if not args.keep and not args.dir:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
