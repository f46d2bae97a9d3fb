"""Analysis throughput: VGT (both methods), one smoothing pass, invariants and classes.

Run by hand (not a test)::

    python benchmarks/analysis_throughput.py                 # 200k and 1M particles, 3D
    python benchmarks/analysis_throughput.py --sizes 200000 --threads 2
    python benchmarks/analysis_throughput.py --pynbody .baselines/pynbody-venv/bin/python

Each size runs in its own process (peak memory is that run's own) on one 3D frame of
randomly jittered lattice particles (jitter 0.2 dx, about 55 neighbours) carrying a Burgers
vortex, stored in random order (as a solver history is, by id, once the flow has mixed).
Every stage is run once to compile (or load numba's cache), then ``--repeat`` times (default
3), and the fastest time is reported: on a shared 2-core machine the spread between runs is
10-30%, and the minimum is the least disturbed. The VGT times include the frame's
neighbour search (each run gets a new frame); the smoothing reuses it (flowstruct memoises
the last frames' neighbour lists), as in the chain VGT -> smooth on one frame. Also timed:
the first frame's whole chain in a fresh process (its arrays land in memory the process
has never touched). Pair interactions per second count the neighbours of each particle
within the kernel support, once per pass over them.

With ``--pynbody PYTHON`` (the python of a pynbody 2.8 venv, see the README) each
size is then run through benchmarks/pynbody_vgt.py in that python, on the same particles
with the same kernel (Wendland C2) and thread count: pynbody has no VGT of its own, so
eq. 27 and the correction's moment matrix are summed with its pair API
(``KDTree.pair_reduce`` in gather mode, a numba pair kernel, as its documentation advises),
after its tree build and smoothing-length search (``populate('hsm')``, 55 neighbours
within 2 h_a), which are counted in its times as our neighbour search is in ours. Printed:
pynbody's stage times and our speed-up on eq. 27 (ours "sph" vs its search + VGT pass) and
on the corrected VGT (ours "corrected" vs its search + VGT pass + moment-matrix pass +
solve), best of ``--repeat`` on both sides. pynbody's h is adaptive (exactly 55 particles
within 2 h_a), ours one fixed h (55 on average), so the pair counts agree to 2% (printed).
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
    from solver.core.kernels import smoothing_length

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
    rss_input = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    chain(next_frame())
    t_first = time.perf_counter() - t0
    rss_first = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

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

    from flowstruct.gradients import search

    # The neighbour counts of the last search (the frames differ by 1e-9 m: the same).
    count = search.NEIGHBOUR_CACHE.newest().count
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
        "rss_input_mib": rss_input, "rss_first_chain_mib": rss_first,
    }))


#: Pair evaluations per second that 2 cores of the development machine allow (issue 29):
#: the yardstick the pair rates are printed against.
PAIR_LIMIT = 1e9


def pynbody_run(python, size, threads, repeat):
    """benchmarks/pynbody_vgt.py in a pynbody venv's python: its JSON line, as a dict."""
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pynbody_vgt.py")
    out = subprocess.run([python, script, "--particles", str(size), "--threads", str(threads),
                          "--repeat", str(repeat)],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def speed_up(base_seconds, our_seconds):
    ratio = base_seconds / our_seconds
    return f"ours {ratio:.1f}x faster" if ratio >= 1 else f"ours {1 / ratio:.1f}x slower"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[200_000, 1_000_000])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3,
                        help="timed runs per stage; the fastest is reported")
    parser.add_argument("--pynbody", metavar="PYTHON",
                        help="python of a pynbody 2.8 venv, to time its VGT side by side")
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
              f"peak RSS {r['rss_first_chain_mib']:.0f} MiB after one frame's chain "
              f"({r['rss_input_mib']:.0f} MiB before it: the interpreter and the three "
              f"frames), {r['peak_rss_mib']:.0f} MiB at the end (two frames' neighbour "
              f"lists memoised, one recycled)")
        print(f"   VGT sph {s['vgt_sph']:.2f} s ({p['vgt_sph']:.3g} pairs/s), corrected "
              f"{s['vgt_corrected']:.2f} s ({p['vgt_corrected']:.3g} pairs/s), smoothing "
              f"{s['smooth']:.2f} s ({p['smooth']:.3g} pairs/s), normalise "
              f"{s['normalise']:.2f} s, invariants {s['invariants']:.2f} s, classes "
              f"{s['classify']:.2f} s")
        print(f"   whole chain (corrected -> smooth -> normalise -> invariants -> classes): "
              f"{s['chain']:.2f} s; the first frame of a fresh process: "
              f"{s['first_chain']:.2f} s ({s['first_chain'] / s['chain']:.2f}x the next)")
        print(f"   pair rates against the ~{PAIR_LIMIT:.0e} pairs/s of these 2 cores: VGT "
              f"corrected (search included) {p['vgt_corrected'] / PAIR_LIMIT:.1%}, smoothing "
              f"{p['smooth'] / PAIR_LIMIT:.1%}")
        if args.pynbody:
            b = pynbody_run(args.pynbody, size, args.threads, args.repeat)
            bs, nb = b["seconds"], b["seconds"]["numba"]
            base_sph = bs["search"] + nb["vgt"]
            base_corr = base_sph + nb["correction"]
            base_pairs = (b["mean_neighbours"] - 1) * b["particles"]
            print(f"   pynbody {b['pynbody']} (pair_reduce, gather, numba pair kernel, Wendland "
                  f"C2, h from {b['nsmooth']} neighbours, {b['mean_neighbours']:.1f} "
                  f"neighbours): tree + h search {bs['search']:.2f} s, VGT "
                  f"{nb['vgt']:.2f} s ({base_pairs / nb['vgt']:.3g} pairs/s), correction "
                  f"{nb['correction']:.2f} s (moment matrix "
                  f"{nb['moment_matrix']:.2f} s + solve {nb['solve']:.2f} s); its C++ "
                  f"div + curl {bs['builtin_div_curl']:.2f} s; peak RSS "
                  f"{b['peak_rss_mib']:.0f} MiB")
            print(f"   ours vs pynbody, both incl. the neighbour search: eq. 27 VGT "
                  f"{s['vgt_sph']:.2f} s vs {base_sph:.2f} s ({speed_up(base_sph, s['vgt_sph'])}"
                  f"); corrected VGT {s['vgt_corrected']:.2f} s vs {base_corr:.2f} s "
                  f"({speed_up(base_corr, s['vgt_corrected'])})")


if __name__ == "__main__":
    main()
