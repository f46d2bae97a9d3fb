"""Measure particle-history chunk shapes: write, read one frame, read one particle.

Writes a synthetic 3D float64 history (default 100 frames x 50 000 particles, nine
per-frame variables) with several chunk shapes (frames, particles) and times:

- write: writing every frame, with the per-frame sync the solver does;
- frame: reading one whole frame (every per-frame variable) from a freshly opened file;
- particle: reading one particle's whole history (every per-frame variable), ditto;
- xarray frames: ``open_history(path, chunks={"time": 1})`` and loading ``position``
  frame after frame, all frames.

The files are written with the writer's defaults (the frames layout, zlib + shuffle,
fletcher32) but for the chunk shape. Reads are the median over random frames /
particles, best of two rounds. The OS page
cache is warm (the file was just written): the numbers measure netCDF/HDF5 chunk
handling, not the disk.

    python benchmarks/history_chunks.py [--frames 100] [--particles 50000]
"""

import argparse
import os
import statistics
import tempfile
import time

import netCDF4
import numpy as np

from flowstruct import open_history
from solver.core.history import HistoryWriter

FRAME_VARIABLES = ("time", "x", "y", "z", "vx", "vy", "vz", "density", "pressure")


def attrs():
    return {
        "scene": "bench", "kernel": "wendland_c2", "dimension": 3, "spacing": 0.01,
        "smoothing_length": 0.0118, "neighbours": 55.0, "rho0": 1000.0, "c_s": 20.0,
        "gamma": 7.0, "alpha": 0.3, "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False, False), "domain_lower": (0.0, 0.0, 0.0),
        "domain_upper": (1.0, 1.0, 1.0), "precision": "float64", "code_version": "bench",
        "scene_toml": "",
    }


def write(path, n_frames, n_particles, chunks):
    rng = np.random.default_rng(0)
    position = rng.random((n_particles, 3))
    velocity = rng.random((n_particles, 3))
    density = rng.random(n_particles)
    start = time.perf_counter()
    with HistoryWriter(
        path, particle_id=np.arange(n_particles), mass=np.ones(n_particles),
        kind=np.zeros(n_particles, dtype=np.int8), dimension=3, attrs=attrs(),
        chunk_frames=chunks[0], chunk_particles=chunks[1],
    ) as writer:
        for frame in range(n_frames):
            # A small drift per frame: the positions stay inside the declared domain,
            # which open_history checks.
            writer.write_frame(0.01 * frame, position + 1e-3 * frame, velocity, density,
                               density)
    return time.perf_counter() - start


def timed_reads(path, selections):
    times = []
    for selection in selections:
        start = time.perf_counter()
        with netCDF4.Dataset(path) as ds:
            for name in FRAME_VARIABLES:
                ds[name][selection]
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def xarray_frames(path):
    start = time.perf_counter()
    ds = open_history(path, chunks={"time": 1})
    for frame in range(ds.sizes["time"]):
        ds["position"].isel(time=frame).load()
    ds.close()
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--particles", type=int, default=50_000)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    frames = [(int(f), slice(None)) for f in rng.integers(0, args.frames, args.repeats)]
    particles = [(slice(None), int(p)) for p in rng.integers(0, args.particles, args.repeats)]
    shapes = [(1, args.particles), (1, 4096), (2, 4096), (4, 4096), (8, 4096), (4, 16384),
              (16, 1024), (args.frames, 1024)]
    print(f"{args.frames} frames x {args.particles} particles, 3D float64, "
          f"{len(FRAME_VARIABLES)} per-frame variables; times best of 2")
    print("| chunk (frames, particles) | write all [s] | one frame [ms] | one particle [ms] "
          "| xarray, all frames [s] |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.nc")
        for shape in shapes:
            results = []
            for _ in range(2):
                write_s = write(path, args.frames, args.particles, shape)
                results.append((
                    write_s,
                    timed_reads(path, frames),
                    timed_reads(path, particles),
                    xarray_frames(path),
                ))
                os.remove(path)
            write_s, frame_s, particle_s, xarray_s = np.min(results, axis=0)
            print(f"| {shape} | {write_s:.2f} | {1e3 * frame_s:.1f} | {1e3 * particle_s:.1f} "
                  f"| {xarray_s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
