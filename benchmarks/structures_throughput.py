"""Throughput of structure labelling and properties on one large frame.

The frame: a 3D Taylor-Green field ``u = sin X cos Y cos Z``, ``v = -cos X sin Y cos Z``,
``w = 0`` (``X = 2 pi m x``, m = ``--modes``) on a jittered lattice of n^3 particles in the periodic unit box
(``h = 1.3 dx``, ~73 neighbours within 2 h), in random (id) order as a history stores them.
Its VGT is the exact gradient and its classes come from :func:`flowstruct.classify_flow`;
neither is timed: the time is what :func:`flowstruct.label_structures` (given ``classes``
and ``vgt``) and :func:`flowstruct.structure_properties` (given ``vgt``) add to the VGT
chain. The same labels are also found with ``scipy.spatial.cKDTree.query_pairs`` (periodic
``boxsize``) and ``scipy.sparse.csgraph.connected_components``, the alternative the labelling
was chosen against, and the two partitions are checked equal.

    python benchmarks/structures_throughput.py            # 1M particles (n = 100)
    python benchmarks/structures_throughput.py --n 60 --repeat 3 --no-scipy

Prints the load average before and after (the machine may be shared).

Measured 2026-12-18 on the 2-core development machine shared with five other sessions
(load average 11-13, so wall times are stretched several-fold), NUMBA_NUM_THREADS=2, best of
3: Taylor-Green (50% of 1M particles rotation dominated, one percolating structure):
labels 1.09 s wall / 0.52 CPU-s, properties 0.28 s / 0.13 CPU-s, total 1.37 s wall,
0.65 CPU-s; ``--blobs`` (24%): total 0.65 s wall, 0.31 CPU-s. Before the properties'
compiled passes (the numpy.bincount reductions, load 9-12): properties 1.01 s / 0.35 CPU-s,
total 2.57 s wall / 0.88 CPU-s (``--blobs`` 1.36 s / 0.47). The CPU seconds, which the
load stretches far less, put a frame at 0.3-0.65 s on 2 free cores: the 1 s target is met
in CPU time; the wall time on the loaded machine is still above it for the percolating
case. What is left of the labels' 0.52 CPU-s: the union-find (~0.3), and gathering the
members' positions and rotation senses into cell order (~0.1, random reads: a history
stores particles in id order). cKDTree.query_pairs + csgraph on the same members, without
the co-rotation rule: 9.6 s wall against our 1.19 s, same partition.

On the idle machine (load average 1.3, the same day, best of 3, ``--no-scipy``): labels
0.394 s wall / 0.520 CPU-s, properties 0.105 s / 0.112 CPU-s: 0.499 s per 1M-particle frame.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import xarray as xr

import flowstruct


def frame(n, modes=1, seed=0):
    rng = np.random.default_rng(seed)
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = (x + rng.uniform(-0.2, 0.2, x.shape) * dx) % 1.0
    x = x[rng.permutation(len(x))]
    k = 2.0 * np.pi * modes
    X, Y, Z = (k * x).T
    s, c = np.sin, np.cos
    v = np.stack([s(X) * c(Y) * c(Z), -c(X) * s(Y) * c(Z), np.zeros_like(X)], axis=1)
    A = np.zeros((len(x), 3, 3))
    A[:, 0] = k * np.stack([c(X) * c(Y) * c(Z), -s(X) * s(Y) * c(Z), -s(X) * c(Y) * s(Z)], 1)
    A[:, 1] = k * np.stack([s(X) * s(Y) * c(Z), -c(X) * c(Y) * c(Z), c(X) * s(Y) * s(Z)], 1)
    ds = flowstruct.from_arrays(x, v, 1000.0 * dx ** 3, np.full(len(x), 1000.0), 1.3 * dx,
                                periodic=np.array([1, 1, 1]), domain_lower=np.zeros(3),
                                domain_upper=np.ones(3))
    labels = ["x", "y", "z"]
    vgt = xr.DataArray(A, dims=("particle", "i", "j"), coords={"i": labels, "j": labels},
                       attrs={"units": "s-1"})
    return ds, vgt


def blob_classes(x, classes, seed=1):
    """Rotation dominated where a random smooth field (24 Fourier modes, wavenumbers up to
    6 per box) is above 0.7 standard deviations: many separate blobs of all sizes, the
    harder case for the union-find (fewer candidates already joined)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(-6, 7, (24, 3))
    phase = rng.uniform(0, 2 * np.pi, 24)
    f = np.cos(2 * np.pi * x @ k.T + phase).sum(axis=1)
    codes = np.where(f > 0.7 * f.std(), 1, 2).astype(np.int8)
    return classes.copy(data=codes)


def scipy_labels(x, member, radius):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rows = np.flatnonzero(member)
    tree = cKDTree(x[rows], boxsize=1.0)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(rows.size, rows.size))
    _, comp = connected_components(graph, directed=False)
    return rows, comp, len(pairs)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="particles per axis (n^3)")
    parser.add_argument("--modes", type=int, default=4,
                        help="Taylor-Green cells per axis / 2 (more: more, smaller structures)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-scipy", action="store_true")
    parser.add_argument("--blobs", action="store_true",
                        help="classes from a random field: many separate structures")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}, cores: {os.cpu_count()}, "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}")
    ds, vgt = frame(args.n, args.modes)
    classes = flowstruct.classify_flow(flowstruct.invariants(flowstruct.normalise_vgt(vgt)))
    if args.blobs:
        classes = blob_classes(ds.position.values.reshape(-1, 3), classes)
    member = (classes.values == 1)
    print(f"{ds.sizes['particle']} particles, {member.mean():.1%} rotation dominated")
    small = ds.isel(particle=slice(0, 1000))
    flowstruct.structure_properties(small, flowstruct.label_structures(
        small, classes=classes[:1000], vgt=vgt[:1000]), vgt=vgt[:1000])  # compile
    # Wall and CPU (all threads) seconds: on a shared machine the wall time stretches
    # with the load, the CPU time much less; CPU / 2 is the wall time 2 free cores need.
    best = {"label": (np.inf, np.inf), "properties": (np.inf, np.inf)}
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        labels = flowstruct.label_structures(ds, classes=classes, vgt=vgt)
        labels = labels.compute()
        t1, c1 = time.perf_counter(), time.process_time()
        props = flowstruct.structure_properties(ds, labels, vgt=vgt)
        t2, c2 = time.perf_counter(), time.process_time()
        best["label"] = min(best["label"], (t1 - t, c1 - c))
        best["properties"] = min(best["properties"], (t2 - t1, c2 - c1))
    count = int(props.sizes["structure"])
    print(f"structures: {count}, largest {int(props.n_particles.max())} particles")
    for name, (wall, cpu) in best.items():
        print(f"{name}: {wall:.3f} s wall, {cpu:.3f} CPU-s")
    wall = best["label"][0] + best["properties"][0]
    cpu = best["label"][1] + best["properties"][1]
    print(f"total: {wall:.3f} s wall, {cpu:.3f} CPU-s (best of {args.repeat})")
    if not args.no_scipy:
        radius = labels.attrs["link_radius"]
        t = time.perf_counter()
        # Without the co-rotation rule: the scipy side has no per-pair test.
        plain = flowstruct.label_structures(ds, classes=classes, vgt=vgt, same_sense=False,
                                            min_particles=1).values
        t1 = time.perf_counter()
        x = ds.position.values.reshape(-1, 3)  # the one frame
        rows, comp, npairs = scipy_labels(x, member, radius)
        t2 = time.perf_counter()
        plain = plain.reshape(-1)
        same = len(set(zip(plain[rows], comp))) == len(set(plain[rows])) == len(set(comp))
        print(f"no sense rule, every component: ours {t1 - t:.3f} s; cKDTree.query_pairs "
              f"({npairs} pairs) + csgraph {t2 - t1:.3f} s; same partition: {same}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
