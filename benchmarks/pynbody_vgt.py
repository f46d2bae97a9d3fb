"""Baseline for benchmarks/analysis_throughput.py: a VGT and its correction with pynbody 2.8.

Run with the python of a throwaway pynbody venv (not the project's;
``bash benchmarks/baselines/pynbody_setup.sh`` makes it), usually through ``analysis_throughput.py --pynbody
PYTHON``::

    .baselines/pynbody-venv/bin/python benchmarks/pynbody_vgt.py --particles 200000
    .baselines/pynbody-venv/bin/python benchmarks/pynbody_vgt.py --check

pynbody has no velocity gradient tensor of its own: its KD-tree offers divergence and curl
(``KDTree.sph_divergence``, ``sph_curl``) and, since 2.6, a pair API
(``KDTree.pair_reduce``) that sums a user's per-pair function over the neighbour pairs.
This script writes eq. 27 (``A_a^ij = sum_b m_b/rho_b (v_b - v_a)^i d_j W_ab``) and the
first-order correction's moment matrix (``M_a^kj = sum_b m_b/rho_b (x_b - x_a)^k d_j
W_ab``, then ``A = A_sph M^-1``) as such functions, the way pynbody's documentation
advises for anything but a one-off: a ``numba.njit(parallel=True)`` pair kernel passed
through ``pynbody.kdtree.buffered_kernel``, in ``'gather'`` mode (the pairs with
``r <= 2 h_a``, as eq. 27 sums). With ``--numpy`` the same sums are also timed as plain
numpy callbacks using the tree's own ``kernel.gradient`` (no numba).

The particles are built exactly as analysis_throughput.py builds them (jittered lattice of
``m^3`` points, ``dx = 0.01``, jitter 0.2 dx, random order from ``default_rng(0)``,
Burgers vortex, masses ``1000 dx^3``, density 1000); ``--layout random`` puts the same
number uniformly at random in the same box instead. The kernel is pynbody's Wendland C2
(ours). pynbody does not take a fixed smoothing length: it sets ``h_a`` to half the
distance to the particle's ``--neighbours``-th nearest neighbour (self included), so with
55 every particle has exactly 55 particles within ``2 h_a`` where ours (one fixed h) has 55
on average. The tree build and that search (``populate('hsm')``) are timed as "search",
since our VGT times include our neighbour search.

Every stage runs once to warm up (numba compiles), then ``--repeat`` times; the fastest
is reported, in one JSON line with peak RSS.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numba
import numpy as np
import pynbody
from pynbody.kdtree import KDTree, buffered_kernel


def particles(n_target, layout):
    """The frame of analysis_throughput.py (or uniformly random points in its box)."""
    dx = 0.01
    m = round(n_target ** (1 / 3))
    axis = (np.arange(m) + 0.5) * dx
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    x = (grid + rng.uniform(-0.2, 0.2, grid.shape) * dx)[rng.permutation(len(grid))]
    if layout == "random":
        x = rng.uniform(0.0, m * dx, grid.shape)
    c = x - 0.5 * m * dx
    r2 = c[:, 0] ** 2 + c[:, 1] ** 2
    a, gamma, nu = 1.0, 1.0, 1e-3
    vt = gamma / (2 * np.pi) * (1 - np.exp(-a * r2 / (4 * nu))) / np.maximum(r2, 1e-30)
    v = np.stack([-a * c[:, 0] / 2 - vt * c[:, 1], -a * c[:, 1] / 2 + vt * c[:, 0],
                  a * c[:, 2]], -1)
    n = x.shape[0]
    return x, v, np.full(n, 1000 * dx**3), np.full(n, 1000.0)


@numba.njit(cache=True, inline="always")
def _wendland_c2_dwdr(r, h):
    # pynbody's WendlandC2Kernel.gradient: d/dr of 21/(16 pi h^3) (1-q/2)^4 (2q+1)
    q = r / h
    t = max(1.0 - 0.5 * q, 0.0)
    return -21.0 * 5.0 * q * t**3 / (16.0 * np.pi * h**4)


@numba.njit(parallel=True, cache=True)
def _outer_grad_w(i, j, dx, r, h, volume, field, out_i):
    """Per pair: ``volume_b (field_b - field_a)^k (grad_a W_ab)^l`` (9 columns, k-major).

    ``dx = x_b - x_a`` (pynbody's pair convention), so ``grad_a W_ab = -dW/dr dx / r``.
    With ``field = velocity`` this is eq. 27's summand; with ``field = position``, the
    moment matrix's.
    """
    for p in numba.prange(len(i)):
        a, b = i[p], j[p]
        s = -_wendland_c2_dwdr(r[p], h[a]) / r[p] * volume[b]
        for k in range(3):
            d = (field[b, k] - field[a, k]) * s
            for m in range(3):
                out_i[p, 3 * k + m] = d * dx[p, m]


def numba_sum(tree, h, volume, field):
    return tree.pair_reduce(buffered_kernel(_outer_grad_w, h, volume, field, ncols=9,
                                            both_ends=False), mode="gather")


def numpy_sum(tree, h, volume, field):
    kernel = tree.kernel

    def pairs(i, j, dx, r):
        s = -kernel.gradient(r, h[i]) / r * volume[j]
        return ((field[j] - field[i]) * s[:, None])[:, :, None] * dx[:, None, :]

    return tree.pair_reduce(lambda i, j, dx, r: pairs(i, j, dx, r).reshape(-1, 9),
                            mode="gather")


def search(x, mass, neighbours, threads):
    """pynbody's tree and smoothing lengths (what ``f['smooth']`` does), Wendland C2."""
    tree = KDTree(x, mass, leafsize=pynbody.config["sph"]["tree-leafsize"],
                  num_threads=threads)
    tree.set_kernel("WendlandC2Kernel")
    h = np.empty(len(x))
    tree.set_array_ref("smooth", h)
    tree.populate("hsm", neighbours)
    return tree, h


def corrected(A_sph, M):
    # A = A_sph M^-1, i.e. solve M^T A^T = A_sph^T per particle
    At = np.linalg.solve(np.swapaxes(M, 1, 2), np.swapaxes(A_sph, 1, 2))
    return np.swapaxes(At, 1, 2)


def run(n_target, layout, neighbours, threads, repeat, with_numpy):
    numba.set_num_threads(threads)
    pynbody.config["number_of_threads"] = threads
    x, v, mass, rho = particles(n_target, layout)
    volume = mass / rho
    n = len(x)

    def timed(fn, *args):
        out = fn(*args)  # warm up: numba compiles (or loads its cache), memory is touched
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = fn(*args)
            best = min(best, time.perf_counter() - t0)
        return out, best

    (tree, h), t_search = timed(search, x, mass, neighbours, threads)
    seconds = {"search": t_search}
    variants = [("numba", numba_sum)] + ([("numpy", numpy_sum)] if with_numpy else [])
    for name, pair_sum in variants:
        A_sph, t_vgt = timed(pair_sum, tree, h, volume, v)
        M, t_moment = timed(pair_sum, tree, h, volume, x)
        _A, t_solve = timed(corrected, A_sph.reshape(n, 3, 3), M.reshape(n, 3, 3))
        seconds[name] = {"vgt": t_vgt, "correction": t_moment + t_solve,
                         "moment_matrix": t_moment, "solve": t_solve}
    # Reference: pynbody's own compiled velocity derivatives (divergence and curl, one
    # gather pass each, C++), on the same tree and h.
    tree.set_array_ref("mass", mass)
    tree.set_array_ref("rho", rho)
    _d, t_div = timed(tree.sph_divergence, v, neighbours)
    _c, t_curl = timed(tree.sph_curl, v, neighbours)
    seconds["builtin_div_curl"] = t_div + t_curl

    counts = np.zeros(n, dtype=np.int64)
    for i, *_ in tree.pair_blocks(mode="gather", reuse_buffer=True):
        counts += np.bincount(i, minlength=n)
    print(json.dumps({
        "particles": n, "layout": layout, "threads": threads, "nsmooth": neighbours,
        "mean_neighbours": float(counts.mean()) + 1, "pynbody": pynbody.__version__,
        "numba": numba.__version__, "seconds": seconds,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }))


def check():
    """Both pair sums against known answers on 8000 jittered particles."""
    pynbody.config["number_of_threads"] = 2
    x, _, mass, rho = particles(8000, "lattice")
    G = np.array([[0.1, -2.0, 0.3], [1.5, 0.2, -0.7], [0.4, 0.9, -0.3]])
    v = x @ G.T
    tree, h = search(x, mass, 55, 2)
    for pair_sum in (numba_sum, numpy_sum):
        A_sph = pair_sum(tree, h, mass / rho, v).reshape(-1, 3, 3)
        M = pair_sum(tree, h, mass / rho, x).reshape(-1, 3, 3)
        # a linear field: eq. 27 gives G M exactly, the correction G to round-off
        assert np.allclose(A_sph, G @ M, rtol=0, atol=1e-10), pair_sum.__name__
        assert np.allclose(corrected(A_sph, M), G, rtol=0, atol=1e-10), pair_sum.__name__
    print("ok: eq. 27 = G M and the correction recovers G to 1e-10 (numba and numpy sums)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=float, default=200_000)
    parser.add_argument("--layout", choices=["lattice", "random"], default="lattice")
    parser.add_argument("--neighbours", type=int, default=55,
                        help="pynbody's nsmooth: particles within 2 h_a, self included")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--numpy", action="store_true",
                        help="also time the pair sums as numpy callbacks (no numba)")
    parser.add_argument("--check", action="store_true",
                        help="check the pair sums on a linear field and exit")
    args = parser.parse_args()
    if args.check:
        check()
        return
    run(args.particles, args.layout, args.neighbours, args.threads, args.repeat, args.numpy)


if __name__ == "__main__":
    main()
