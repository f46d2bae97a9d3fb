"""Analysis throughput: VGT (both methods), one smoothing pass, invariants and classes.

Run by hand (not a test)::

    python benchmarks/analysis_throughput.py                 # 200k and 1M particles, 3D
    python benchmarks/analysis_throughput.py --sizes 200000 --threads 2

Each size runs in its own process (peak memory is that run's own) on one 3D frame of
randomly jittered lattice particles (jitter 0.2 dx, about 55 neighbours) carrying a Burgers
vortex, stored in random order (as a solver history is, by id, once the flow has mixed).
Every stage is run once to compile (or load numba's cache), then ``--repeat`` times (default
3), and the fastest time is reported: on a shared 2-core machine the spread between runs is
10-30%, and the minimum is the least disturbed. The VGT times include the frame's neighbour search; the
smoothing reuses it (flowstruct memoises the last frames' neighbour lists), as it does
in the chain VGT -> smooth on one frame. Pair interactions per second count the neighbours of each
particle within the kernel support, once per pass over them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def one_run(n_target, threads, repeat):
    import numba
    import numpy as np

    import flowstruct
    from solver.sph.kernels import smoothing_length

    numba.set_num_threads(threads)
    dx = 0.01
    m = round(n_target ** (1 / 3))
    axis = (np.arange(m) + 0.5) * dx
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    # Stored in random order, as an evolved solver history (kept by particle id) is.
    x = (grid + rng.uniform(-0.2, 0.2, grid.shape) * dx)[rng.permutation(len(grid))]
    c = x - 0.5 * m * dx
    r2 = c[:, 0] ** 2 + c[:, 1] ** 2
    a, gamma, nu = 1.0, 1.0, 1e-3
    vt = gamma / (2 * np.pi) * (1 - np.exp(-a * r2 / (4 * nu))) / np.maximum(r2, 1e-30)
    v = np.stack([-a * c[:, 0] / 2 - vt * c[:, 1], -a * c[:, 1] / 2 + vt * c[:, 0],
                  a * c[:, 2]], -1)
    n = x.shape[0]
    h = smoothing_length(dx, 55, 3)

    def frame(shift):
        return flowstruct.from_arrays(x + shift, v, np.full(n, 1000 * dx**3),
                                      np.full(n, 1000.0), h)

    # Three frames that differ by a 1e-9 m shift: each VGT run gets a frame whose
    # neighbours were not searched yet (flowstruct memoises the last two searches), as in
    # a history processed frame after frame.
    frames = [frame(k * 1e-9) for k in range(3)]
    turn = [0]

    def next_frame():
        turn[0] += 1
        return frames[turn[0] % 3]


    # The first 1M-particle chain of a fresh process, after compiling on a tiny frame: its
    # arrays land in memory the process has never touched (page faults).
    tiny = flowstruct.from_arrays(x[:2000], v[:2000], np.full(2000, 1000 * dx**3),
                                  np.full(2000, 1000.0), h)

    def chain(ds):
        A = flowstruct.velocity_gradient(ds)
        inv = flowstruct.invariants(flowstruct.normalise_vgt(flowstruct.smooth_vgt(A, ds, 0.5)))
        return flowstruct.classify_flow(inv)

    chain(tiny)
    t0 = time.perf_counter()
    chain(next_frame())
    t_first = time.perf_counter() - t0

    def timed(fn):
        fn()  # compile or load the cache
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = fn()
            if hasattr(out, "compute"):
                out = out.compute()
            best = min(best, time.perf_counter() - t0)
        return out, best

    _A_sph, t_sph = timed(lambda: flowstruct.velocity_gradient(next_frame(), method="sph"))
    A, t_corr = timed(lambda: flowstruct.velocity_gradient(next_frame(), method="corrected"))
    ds = frames[turn[0] % 3]
    # The smoothing reuses the last VGT's search, as in the chain on one frame.
    As, t_smooth = timed(lambda: flowstruct.smooth_vgt(A, ds, 0.5))
    An, t_norm = timed(lambda: flowstruct.normalise_vgt(As))
    inv, t_inv = timed(lambda: flowstruct.invariants(An))
    _cls, t_cls = timed(lambda: flowstruct.classify_flow(inv))

    from solver.sph.neighbours import make_grid, neighbour_list

    g = make_grid(x.min(axis=0) - 1e-9, x.max(axis=0) + 1e-9, [False] * 3, 2 * h)
    *_, count, _ = neighbour_list(x, np.zeros(n, np.int8), g, 2 * h, 128)
    pairs = float(count.sum())
    t_chain = t_corr + t_smooth + t_norm + t_inv + t_cls
    print(json.dumps({
        "particles": n, "threads": threads, "mean_neighbours": pairs / n + 1,
        "seconds": {"vgt_sph": t_sph, "vgt_corrected": t_corr, "smooth": t_smooth,
                    "normalise": t_norm, "invariants": t_inv, "classify": t_cls,
                    "chain": t_chain, "first_chain": t_first},
        "pair_interactions_per_second": {"vgt_sph": pairs / t_sph,
                                         "vgt_corrected": pairs / t_corr,
                                         "smooth": pairs / t_smooth},
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[200_000, 1_000_000])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3,
                        help="timed runs per stage; the fastest is reported")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        one_run(float(args.child[0]), int(args.child[1]), int(args.child[2]))
        return
    print(f"# analysis throughput, 3D, jittered lattice, {args.threads} threads, best of "
          f"{args.repeat}, load average {os.getloadavg()[0]:.2f}")
    for size in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--child", str(size), str(args.threads),
                              str(args.repeat)],
                             capture_output=True, text=True, check=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        s, p = r["seconds"], r["pair_interactions_per_second"]
        print(f"{r['particles']:>9,d} particles, {r['mean_neighbours']:.1f} neighbours, "
              f"peak RSS {r['peak_rss_mib']:.0f} MiB")
        print(f"   VGT sph {s['vgt_sph']:.2f} s ({p['vgt_sph']:.3g} pairs/s), corrected "
              f"{s['vgt_corrected']:.2f} s ({p['vgt_corrected']:.3g} pairs/s), smoothing "
              f"{s['smooth']:.2f} s ({p['smooth']:.3g} pairs/s), normalise "
              f"{s['normalise']:.2f} s, invariants {s['invariants']:.2f} s, classes "
              f"{s['classify']:.2f} s")
        print(f"   whole chain (corrected -> smooth -> normalise -> invariants -> classes): "
              f"{s['chain']:.2f} s; the first frame of a fresh process: "
              f"{s['first_chain']:.2f} s")


if __name__ == "__main__":
    main()
