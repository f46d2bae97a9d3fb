"""An XDMF description beside a particle history, so that ParaView opens the netCDF in place.

The history's on-disk layout (``data_schema.md``) is CF trajectories: every per-frame
variable is an HDF5 dataset ``(obs, trajectory)``. :func:`write_xdmf` describes each
frame as Polyvertex grids whose coordinates and attributes are XDMF ``HyperSlab``s of
those datasets (row ``obs = k``), so nothing is copied.

A compact history stores its static particles' (the walls') position and velocity in
frame 0 only (NaN in later frames, ``data_schema.md``, *Static particles*). So that the
walls show in every frame, each frame is a spatial collection of grids over runs of
contiguous particle columns: the moving particles' runs slab row k, the static
particles' runs slab row 0 for their coordinates and velocity (their density and
pressure are stored every frame: row k). Plain ``HyperSlab`` DataItems over HDF5
datasets are what ParaView's Xdmf3 reader resolves; the solver writes the walls as one
contiguous run, so a frame is two grids. Where the static columns are scattered in more
than :data:`MAX_RUNS` runs, every frame is one grid of row k (walls NaN after frame 0)
and a warning says so.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from ..api import public

#: Most column runs (of static or moving particles) a frame is cut into.
MAX_RUNS = 16


def column_runs(static):
    """[(start, stop, is_static)] runs of equal ``static`` over the particle columns."""
    static = np.asarray(static, dtype=bool)
    if static.size == 0:
        return []
    edges = np.flatnonzero(np.diff(static.astype(np.int8))) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [static.size]])
    return [(int(a), int(b), bool(static[a])) for a, b in zip(starts, stops)]


def _read_layout(history):
    """What the XDMF needs from the file: shapes, times, names, the static columns."""
    import h5py

    with h5py.File(history, "r") as f:
        if "trajectory" not in f or "x" not in f:
            raise ValueError(f"{history}: not a particle history (no 'trajectory' or 'x')")
        n_obs, n_particle = f["x"].shape
        three_d = "z" in f
        if "time" in f:  # time(obs), or time(obs, trajectory) in legacy files
            time = f["time"][:]
            time = time[:, 0] if time.ndim == 2 else time
        else:
            time = np.arange(n_obs, dtype=float)
        kinds = np.atleast_1d(f.attrs.get("static_kinds", ())).astype(np.int64)
        static = (np.isin(f["kind"][:], kinds) if kinds.size and "kind" in f
                  else np.zeros(n_particle, dtype=bool))
        return {
            "n_obs": n_obs, "n_particle": n_particle, "time": time,
            "precision": {4: "4", 8: "8"}[f["x"].dtype.itemsize],
            "field_precision": {name: str(f[name].dtype.itemsize)
                                for name in ("density", "pressure", "vx") if name in f},
            "coords": ["x", "y", "z"] if three_d else ["x", "y"],
            "scalars": [name for name in ("density", "pressure") if name in f],
            "static": static,
        }


class _Slabs:
    """XML of hyperslabs over the history's datasets (one row, a run of columns)."""

    def __init__(self, ref, layout):
        self.ref, self.layout = ref, layout

    def slab(self, name, row, start, stop, precision):
        n_obs, n_particle = self.layout["n_obs"], self.layout["n_particle"]
        count = stop - start
        return (
            f'<DataItem ItemType="HyperSlab" Dimensions="1 {count}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 2" Format="XML">{row} {start} 1 1 1 {count}</DataItem>'
            f'<DataItem Dimensions="{n_obs} {n_particle}" NumberType="Float" '
            f'Precision="{precision}" Format="HDF">{self.ref}:/{name}</DataItem></DataItem>')

    def grid(self, name, k, run, time=""):
        """One Polyvertex grid: columns ``run``, frame k (row 0 for a static run's x, v)."""
        start, stop, static = run
        layout, count = self.layout, run[1] - run[0]
        row = 0 if static else k
        geometry = "X_Y_Z" if len(layout["coords"]) == 3 else "X_Y"
        coords = "".join(self.slab(c, row, start, stop, layout["precision"])
                         for c in layout["coords"])
        attrs = "".join(
            f'<Attribute Name="{s}" AttributeType="Scalar" Center="Node">'
            f'{self.slab(s, k, start, stop, layout["field_precision"][s])}</Attribute>'
            for s in layout["scalars"])
        vectors = ["v" + c for c in layout["coords"]]
        precision = layout["field_precision"].get("vx", layout["precision"])
        join = ", ".join(f"${i}" for i in range(len(vectors)))
        attrs += (
            '<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
            f'<DataItem ItemType="Function" Function="JOIN({join})" '
            f'Dimensions="{count} {len(vectors)}">'
            + "".join(self.slab(v, row, start, stop, precision) for v in vectors)
            + "</DataItem></Attribute>")
        return (f'<Grid Name="{name}" GridType="Uniform">{time}'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{count}"/>'
                f'<Geometry GeometryType="{geometry}">{coords}</Geometry>{attrs}</Grid>')


def _frame(slabs, k, t, runs):
    """Frame k at time t: one grid, or a spatial collection of the runs' grids."""
    time = f'<Time Value="{t!r}"/>'
    if len(runs) == 1:
        return slabs.grid(f"frame_{k}", k, runs[0], time)
    grids = "".join(
        slabs.grid(f"{'walls' if run[2] else 'particles'}_{i}", k, run)
        for i, run in enumerate(runs))
    return (f'<Grid Name="frame_{k}" GridType="Collection" CollectionType="Spatial">'
            f"{time}{grids}</Grid>")


@public
def write_xdmf(history, out=None, *, overwrite=True):
    """Write an XDMF file that lets ParaView open a particle history in place.

    Parameters
    ----------
    history : path
        A particle-history netCDF-4 file (any layout, ``data_schema.md``).
    out : path, optional
        Default: the history's path with ``.xdmf``.
    overwrite : bool
        Replace an existing ``out`` (else OutputExistsError, before anything is read).

    Returns
    -------
    pathlib.Path

    Notes
    -----
    Each frame is one Polyvertex grid, or (a compact history with static particles) a
    spatial collection whose static grids point at frame 0's rows, so that the walls
    show in every frame (module docstring). Particles absent from a frame have NaN
    coordinates there. ParaView: open the file with the "Xdmf3 Reader T" (or S).
    """
    from ..io.checks import atomic_file, check_input_file, refuse_overwrite

    history = Path(history)
    out = Path(out) if out is not None else history.with_suffix(".xdmf")
    refuse_overwrite([out], [history], overwrite=overwrite)
    check_input_file(history)  # a FIFO would block h5py's open
    layout = _read_layout(history)
    runs = column_runs(layout["static"])
    if len(runs) > MAX_RUNS:
        warnings.warn(f"{history}: the static particles' columns form {len(runs)} runs "
                      f"(more than {MAX_RUNS}); the XDMF shows them in frame 0 only",
                      stacklevel=2)
        runs = [(0, layout["n_particle"], False)]
    if not runs:
        runs = [(0, 0, False)]
    # The path is text of an XML element: escaped (a name may hold <, & or ").
    slabs = _Slabs(escape(os.path.relpath(history, out.parent)), layout)
    frames = []
    for k, t in enumerate(layout["time"]):
        frames.append(_frame(slabs, k, float(t) if np.isfinite(t) else float(k), runs))
    text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="history" GridType="Collection" CollectionType="Temporal">'
            + "\n".join(frames) + "</Grid></Domain></Xdmf>\n")
    with atomic_file(out, "w", overwrite=overwrite) as f:
        f.write(text)
    return out
