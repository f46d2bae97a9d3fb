"""Fig. 7's var(R) split into interior particles and those near a wall or the free surface.

Run by hand on a Test Case I history (not a test)::

    python -m solver run test_case_1 --out tc1.nc --set spacing=0.075 --set end_time=5.25 \\
        --set output_interval=0.05
    python benchmarks/fig7_interior.py tc1.nc 4.71 5.02     # the 0.3 s after the inlet closes

At 0.1-0.15 m, smoothing the VGT (eq. 28) raised var(R) of the normalised R slightly, where
the paper reports a fall (issue 4). This asks where: for eps_A = 0, 0.25 and 0.5 it prints
var(R) over all fluid particles of the frames in [T0, T1], over the interior ones (no wall
particle within one kernel support 2h, and at least 90% of a full support's neighbours, so
not at the free surface) and over the rest, whose kernel sums (and eq. 28's averages) are
cut by a wall or the surface.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from scipy.spatial import cKDTree

import flowstruct


def interior_mask(frame, h, neighbours):
    """Fluid particles with a full kernel support of fluid: no wall particle within 2h and
    at least 90% of the lattice neighbour count (self included) within 2h."""
    x = frame.position.values
    kind = frame.kind.values
    present = np.all(np.isfinite(x), axis=1)
    fluid = present & (kind == 0)
    wall = present & (kind == 1)
    inside = np.zeros(len(x), dtype=bool)
    fluid_tree = cKDTree(x[fluid])
    counts = fluid_tree.query_ball_point(x[fluid], 2 * h, return_length=True)
    full = counts >= 0.9 * (neighbours + 1)
    if wall.any():
        distance, _ = cKDTree(x[wall]).query(x[fluid], k=1)
        full &= distance > 2 * h
    inside[np.flatnonzero(fluid)[full]] = True
    return inside


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("history")
    parser.add_argument("t0", type=float)
    parser.add_argument("t1", type=float)
    parser.add_argument("--eps-A", type=float, nargs="+", default=[0.0, 0.25, 0.5])
    args = parser.parse_args()
    ds = flowstruct.open_history(args.history)
    frames = ds.sel(time=slice(args.t0, args.t1)).load()
    h = float(ds.attrs["smoothing_length"])
    neighbours = float(ds.attrs.get("neighbours", 55.0))
    print(f"# {args.history}: {frames.sizes['time']} frames in [{args.t0}, {args.t1}] s, "
          f"spacing {float(ds.attrs.get('spacing', np.nan))} m")
    masks = [interior_mask(frames.isel(time=t), h, neighbours)
             for t in range(frames.sizes["time"])]
    print(f"{'eps_A':>6} {'all':>10} {'interior':>10} {'near':>10}   (var R; counts)")
    for eps in args.eps_A:
        groups = {"all": [], "interior": [], "near": []}
        for t in range(frames.sizes["time"]):
            frame = frames.isel(time=t)
            A = flowstruct.velocity_gradient(frame)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the stability warning, not at these eps_A
                A = flowstruct.smooth_vgt(A, frame, eps)
            R = flowstruct.invariants(flowstruct.normalise_vgt(A))["R"].values
            ok = np.isfinite(R)
            groups["all"].append(R[ok])
            groups["interior"].append(R[ok & masks[t]])
            groups["near"].append(R[ok & ~masks[t]])
        values = {k: np.concatenate(v) for k, v in groups.items()}
        print(f"{eps:>6g} " + " ".join(f"{np.var(v):10.4e}" for v in values.values())
              + "   (" + ", ".join(f"{len(v)}" for v in values.values()) + ")")


if __name__ == "__main__":
    main()
