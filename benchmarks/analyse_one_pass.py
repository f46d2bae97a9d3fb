"""``flowstruct analyse`` against one pass of its chain by hand, at 1M particles (issue 26).

Run by hand (not a test)::

    python benchmarks/analyse_one_pass.py                  # 1M particles, 2 frames
    python benchmarks/analyse_one_pass.py --particles 200000 --frames 3

A history of ``--particles`` jittered lattice particles (the bottom two layers walls, as a
tank's floor; a Burgers-like vortex whose strength changes from frame to frame) is written
with :func:`flowstruct.write_history` (zlib, walls once) into a temporary folder. Then,
after a small warm-up of both (numba's cache loaded, the first touch of memory paid):

* the chain by hand: for each frame, read it, ``velocity_gradient``, ``smooth_vgt``
  (eq. 28, eps_A = 0.5), ``normalise_vgt`` (eq. 29), ``invariants``, ``classify_flow`` and
  ``qr_pdf`` of the frame (counts summed over the frames): the least work that gives the
  classes and the PDF, nothing written;
* :func:`flowstruct.batch.analyse.analyse_history` on the same history (``figures=False``): the
  same chain, plus the classes file written and compressed, the moments, the PDF file.

Each is timed ``--repeat`` times (default 1: the machine is shared), alternating, and the
fastest kept; printed: both times, their ratio, the 1-minute load average before and after
and the core count (a ratio measured under a load above the core count is only indicative).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def synthesise(path, n_target, frames):
    """A 3D history of about ``n_target`` particles and ``frames`` frames at ``path``."""
    import numpy as np

    import flowstruct

    dx = 0.01
    m = round(n_target ** (1 / 3))
    axis = (np.arange(m) + 0.5) * dx
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    x = (x + rng.uniform(-0.2, 0.2, x.shape) * dx)[rng.permutation(len(x))]
    kind = np.where(x[:, 2] < 2 * dx, 1, 0).astype(np.int8)
    c = x - 0.5 * m * dx
    r2 = (c[:, :2] ** 2).sum(1)
    swirl = np.exp(-r2 / (0.1 * m * dx) ** 2)
    velocity = np.empty((frames, len(x), 3))
    for k in range(frames):
        s = 1.0 + 0.5 * k
        velocity[k] = np.stack([-s * swirl * c[:, 1] - 0.1 * c[:, 0],
                                s * swirl * c[:, 0] - 0.1 * c[:, 1], 0.2 * c[:, 2]], -1)
    velocity[:, kind == 1] = 0.0
    position = np.broadcast_to(x, (frames,) + x.shape)
    density = np.full((frames, len(x)), 1000.0)
    ds = flowstruct.from_arrays(position, velocity, 1000 * dx ** 3, density, 1.3 * dx,
                                time=0.01 * np.arange(frames), kind=kind, spacing=dx,
                                rho0=1000.0)
    flowstruct.write_history(ds, path)
    return len(x)


def chain_by_hand(path):
    """One pass of the chain, frame by frame, nothing written: (classes, PDF counts)."""
    import flowstruct
    from flowstruct.eulerian.pdf import auto_bins

    ds = flowstruct.open_history(path, chunks={"time": 1})
    counts, classes = 0, []
    bins = auto_bins(int((ds.kind.values == 0).sum()) * ds.sizes["time"])
    for k in range(ds.sizes["time"]):
        frame = ds.isel(time=slice(k, k + 1)).compute()
        A = flowstruct.velocity_gradient(frame)
        A = flowstruct.normalise_vgt(flowstruct.smooth_vgt(A, frame, 0.5))
        inv = flowstruct.invariants(A)
        classes.append(flowstruct.classify_flow(inv).values)
        counts = counts + flowstruct.qr_pdf(inv, bins=bins, dims=("time", "particle"),
                                            density=False).values
    ds.close()
    return classes, counts


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args(argv)

    from flowstruct.batch.analyse import analyse_history

    with tempfile.TemporaryDirectory(prefix="analyse_one_pass_") as tmp:
        tmp = Path(tmp)
        small = tmp / "warm.nc"
        synthesise(small, 8000, 2)
        chain_by_hand(small)
        analyse_history(small, tmp / "warm_out", figures=False)
        history = tmp / "big.nc"
        n = synthesise(history, args.particles, args.frames)
        load_before = os.getloadavg()[0]
        hand, tool = [], []
        for _ in range(args.repeat):
            hand.append(timed(chain_by_hand, history))
            tool.append(timed(analyse_history, history, tmp / "out", figures=False))
        load_after = os.getloadavg()[0]
        sizes = {p.name: p.stat().st_size for p in (tmp / "out").iterdir()}
        print(f"{n:,} particles, {args.frames} frames, {os.cpu_count()} cores, "
              f"load {load_before:.1f} before, {load_after:.1f} after")
        print(f"chain by hand (one pass)   {min(hand):7.2f} s  (runs: "
              f"{', '.join(f'{t:.2f}' for t in hand)})")
        print(f"analyse_history            {min(tool):7.2f} s  (runs: "
              f"{', '.join(f'{t:.2f}' for t in tool)})")
        print(f"ratio                      {min(tool) / min(hand):7.2f}")
        print(f"history {history.stat().st_size / 1e6:.1f} MB; "
              + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sizes.items()))


if __name__ == "__main__":
    main()
