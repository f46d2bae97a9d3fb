"""Batch Q-R PDF reduction (``flowstruct pdf``) of a long history: time, throughput, peak memory.

Run by hand (not a test)::

    python benchmarks/pdf_reduction.py                              # 20 frames x 100k particles
    python benchmarks/pdf_reduction.py --frames 100 --particles 1000000 --workers 8 \\
        --memory-limit 4GB --no-baseline                            # the issue's 100 x 1M

A synthetic 3D history is written first (``--dir``, default a temporary directory, deleted
afterwards unless ``--keep``): jittered-lattice fluid particles in a unit cube carrying an
ABC flow whose phase changes from frame to frame, float64, stored by id in random order as
an evolved solver history is. Then, each in its own process (so that each peak memory is
that run's own, read from Linux's VmHWM, the high-water mark of the process's resident
memory):

* ``batch``: :func:`flowstruct.batch.reduce.reduce_histories` over every frame and ``--eps-A``,
  on dask's threads (``--threads``) or, with ``--workers N``, on a distributed LocalCluster
  of N single-threaded worker processes (``--memory-limit`` each); the peak is the
  largest over the client and the workers;
* ``baseline`` (unless ``--no-baseline``): the naive in-memory way, the whole history read
  (``open_history`` without chunks), the chain on all frames at once, one
  ``np.histogram2d`` and ``np.var`` of every sample.

Both give the same counts (checked). Each child first warms numba up on a small frame, so
compilation (or the cache load) is not timed. Reported: seconds, particle-frames per second
(one particle in one frame through VGT, smoothing for every eps_A, invariants, histogram),
frames per second, peak memory, and the batch/baseline ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time


def peak_rss():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return float("nan")


def write_history(path, n_frames, n_particles, seed=0):
    import numpy as np

    from solver.core.history import HistoryWriter
    from solver.core.kernels import smoothing_length

    m = max(2, round(n_particles ** (1 / 3)))
    dx = 1.0 / m
    axis = (np.arange(m) + 0.5) * dx
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    lattice = lattice[rng.permutation(len(lattice))]  # by id, spatially scattered
    n = len(lattice)
    attrs = {
        "scene": "pdf_benchmark", "kernel": "wendland_c2", "dimension": 3, "spacing": dx,
        "smoothing_length": smoothing_length(dx, 55, 3), "neighbours": 55.0, "rho0": 1000.0,
        "c_s": 20.0, "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5,
        "viscosity": 0.0, "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False, False), "domain_lower": (0.0, 0.0, 0.0),
        "domain_upper": (1.0, 1.0, 1.0), "precision": "float64", "code_version": "bench",
        "scene_toml": "",
    }
    k = 2 * np.pi
    with HistoryWriter(path, particle_id=np.arange(n), mass=np.full(n, 1000 * dx ** 3),
                       kind=np.zeros(n, np.int8), dimension=3, attrs=attrs) as writer:
        for f in range(n_frames):
            x = lattice + rng.uniform(-0.15, 0.15, lattice.shape) * dx
            ph, b = 0.3 * f, 0.7 + 0.01 * f
            v = np.stack([np.sin(k * x[:, 2] + ph) + 0.4 * np.cos(k * x[:, 1]),
                          b * np.sin(k * x[:, 0]) + np.cos(k * x[:, 2] + ph),
                          0.4 * np.sin(k * x[:, 1]) + b * np.cos(k * x[:, 0])], -1)
            v += 0.05 * rng.standard_normal(v.shape)  # SPH-like noise: smoothing matters
            writer.write_frame(0.01 * f, x, v, np.full(n, 1000.0), np.zeros(n))
    return n


def _warm_up(tmp):
    """Compile (or load) numba's functions on a small history, outside the timing."""
    from flowstruct.batch.reduce import reduce_histories

    small = os.path.join(tmp, "warm.nc")
    if not os.path.exists(small):
        write_history(small, 1, 3000)
    return small, reduce_histories


def child(mode, path, eps_A, bins, threads, workers, memory_limit, tmp):
    import numba

    numba.set_num_threads(threads)
    small, reduce_histories = _warm_up(tmp)
    result = {"mode": mode}
    if mode == "batch" and workers:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          memory_limit=memory_limit, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            reduce_histories(small, eps_A, bins=bins, client=client, progress=False,
                             numba_threads=1)
            t0 = time.perf_counter()
            ds = reduce_histories(path, eps_A, bins=bins, client=client, progress=True,
                                  numba_threads=1)
            result["seconds"] = time.perf_counter() - t0
            worker_peaks = client.run(peak_rss)
        result["worker_peak_bytes"] = max(worker_peaks.values())
        result["scheduler"] = f"distributed, {workers} workers x 1 thread, limit {memory_limit}"
    elif mode == "batch":
        reduce_histories(small, eps_A, bins=bins, progress=False)
        t0 = time.perf_counter()
        ds = reduce_histories(path, eps_A, bins=bins, progress=True, num_workers=threads)
        result["seconds"] = time.perf_counter() - t0
        result["scheduler"] = f"dask threads x {threads}"
    else:
        import numpy as np

        import flowstruct

        reduce_histories(small, eps_A, bins=bins, progress=False)
        t0 = time.perf_counter()
        hist = flowstruct.open_history(path)  # everything in memory
        A = flowstruct.velocity_gradient(hist)
        counts, r_var = [], []
        edges = None
        for eps in eps_A:
            As = flowstruct.smooth_vgt(A, hist, eps) if eps > 0 else A
            inv = flowstruct.invariants(flowstruct.normalise_vgt(As))
            q, r = inv.Q.values.ravel(), inv.R.values.ravel()
            ok = np.isfinite(q) & np.isfinite(r)
            if edges is None:
                edges = (np.linspace(-0.5, 1.0, bins + 1), np.linspace(-0.2, 0.2, bins + 1))
            c, _, _ = np.histogram2d(q[ok], r[ok], bins=edges)
            counts.append(c)
            r_var.append(float(np.var(r[ok])))
        result["seconds"] = time.perf_counter() - t0
        result["counts"] = np.asarray(counts).astype(np.int64).tolist()
        result["R_var"] = r_var
        result["scheduler"] = f"numpy in memory, numba threads x {threads}"
    if mode == "batch":
        result["counts"] = ds.qr_counts.isel(run=0).values.tolist()
        result["R_var"] = ds.R_var.isel(run=0).values.tolist()
    result["peak_bytes"] = max(peak_rss(), result.get("worker_peak_bytes", 0))
    result["client_peak_bytes"] = peak_rss()
    print("RESULT " + json.dumps(result))


def run_child(args, mode, path, tmp):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", mode, "--path", path,
           "--tmp", tmp, "--threads", str(args.threads), "--bins", str(args.bins),
           "--memory-limit", args.memory_limit, "--eps-A", *map(str, args.eps_A)]
    if args.workers and mode == "batch":
        cmd += ["--workers", str(args.workers)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode != 0 or not lines:
        print(out.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"{mode} run failed (exit {out.returncode})")
    return json.loads(lines[-1][len("RESULT "):])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--particles", type=int, default=100_000,
                   help="particles per frame (rounded to a cube)")
    p.add_argument("--eps-A", dest="eps_A", type=float, nargs="+", default=[0.0, 0.5])
    p.add_argument("--bins", type=int, default=100)
    p.add_argument("--threads", type=int, default=2, help="numba / dask threads")
    p.add_argument("--workers", type=int, default=0,
                   help="distributed LocalCluster workers (default 0: dask threads)")
    p.add_argument("--memory-limit", default="2GB", help="per distributed worker")
    p.add_argument("--no-baseline", action="store_true")
    p.add_argument("--dir", help="where the history goes (default: a temporary directory)")
    p.add_argument("--keep", action="store_true", help="keep the history")
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--path", help=argparse.SUPPRESS)
    p.add_argument("--tmp", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args.child, args.path, tuple(args.eps_A), args.bins, args.threads,
              args.workers, args.memory_limit, args.tmp)
        return

    tmp = args.dir or tempfile.mkdtemp(prefix="pdf_bench_")
    os.makedirs(tmp, exist_ok=True)
    path = os.path.join(tmp, f"history_{args.frames}x{args.particles}.nc")
    try:
        t0 = time.perf_counter()
        if not os.path.exists(path):
            n = write_history(path, args.frames, args.particles)
        else:
            import netCDF4

            with netCDF4.Dataset(path) as nc:
                n = nc.dimensions["trajectory"].size
        size = os.path.getsize(path)
        print(f"history: {args.frames} frames x {n:,} particles, {size / 1e9:.2f} GB "
              f"(written in {time.perf_counter() - t0:.1f} s) in {path}")
        print(f"eps_A {args.eps_A}, {args.bins}x{args.bins} bins, {os.cpu_count()} cores")
        results = [run_child(args, "batch", path, tmp)]
        if not args.no_baseline:
            results.append(run_child(args, "baseline", path, tmp))
        pf = args.frames * n
        for r in results:
            print(f"{r['mode']:9s} {r['seconds']:8.2f} s  {pf / r['seconds']:10.3g} "
                  f"particle-frames/s  {args.frames / r['seconds']:7.3f} frames/s  peak "
                  f"{r['peak_bytes'] / 1e6:8.0f} MB   ({r['scheduler']})")
            if "worker_peak_bytes" in r:
                print(f"{'':9s} worker peak {r['worker_peak_bytes'] / 1e6:.0f} MB, client "
                      f"peak {r['client_peak_bytes'] / 1e6:.0f} MB")
        if len(results) == 2:
            b, base = results
            same = b["counts"] == base["counts"]
            print(f"batch / baseline: time {b['seconds'] / base['seconds']:.2f}x, peak memory "
                  f"{b['peak_bytes'] / base['peak_bytes']:.2f}x; counts identical: {same}; "
                  f"R_var {b['R_var']} vs {base['R_var']}")
            if not same:
                raise SystemExit("batch and baseline counts differ")
    finally:
        if not args.keep and not args.dir:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
