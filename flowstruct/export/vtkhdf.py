"""One VTKHDF file (``.vtkhdf``) holding a whole history as a ParaView time series.

:func:`write_vtkhdf` writes the frames :func:`flowstruct.export.vtk.export_vtk` writes (the same
fields, derived ones computed on the way: eqs. 27-29 and Fig. 9 of "Flow Structure
Detection with Smoothed Particle Hydrodynamics", ``docs/method.md``) as a temporal
VTKHDF ``UnstructuredGrid`` of vertex cells (VTKHDF 2.0, the ``Steps`` group; ParaView
5.12 and later open it as one file). Each frame is one part: its particles' points,
connectivity and point data appended to datasets that grow frame by frame (bounded
memory), compressed by HDF5 (byte shuffle + gzip, so the walls' lattice positions,
repeated in every frame here, cost little). Floats keep the history's precision.

The format (``/VTKHDF`` group, attributes ``Version`` and ``Type``; ``NumberOfPoints``,
``NumberOfCells``, ``NumberOfConnectivityIds`` one value per frame; ``Points``,
``Connectivity``, ``Offsets``, ``Types``, ``PointData/NAME`` concatenated over frames;
``Steps/Values``, ``PartOffsets``, ``NumberOfParts``, ``PointOffsets``, ``CellOffsets``,
``ConnectivityIdOffsets``, ``PointDataOffsets/NAME``) is VTK's VTKHDF specification
(docs.vtk.org, *VTKHDF File Format*). ``tests/flowstruct_tests/export/test_vtkhdf.py`` reads it
back with h5py, every frame from its offsets; ``test_vtk_lean.py`` checks its steps hold
what the export-vtk command's VTU files hold.
"""

from __future__ import annotations

import numpy as np

from .vtu import vector3

#: VTKHDF version written: 2.0 is the first with temporal UnstructuredGrid.
VERSION = (2, 0)
#: HDF5 compression of the growing datasets.
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
#: Rows per HDF5 chunk (one frame of a mid-sized run; bounded for large ones).
_CHUNK_ROWS = 1 << 16


class _Growing:
    """A dataset of rows appended frame by frame (``maxshape`` unlimited, chunked)."""

    def __init__(self, group, name, dtype, components=None):
        shape = (0,) if components is None else (0, components)
        chunks = (_CHUNK_ROWS,) if components is None else (_CHUNK_ROWS, components)
        self.data = group.create_dataset(name, shape=shape, maxshape=(None, *shape[1:]),
                                         dtype=dtype, chunks=chunks, **_COMPRESSION)

    def append(self, values):
        start = self.data.shape[0]
        self.data.resize(start + len(values), axis=0)
        self.data[start:] = values
        return start


def _type_attribute(group, name):
    """An ASCII fixed-length string attribute, as VTK's reader expects ``Type``."""
    import h5py

    text = name.encode("ascii")
    group.attrs.create("Type", text, dtype=h5py.string_dtype("ascii", len(text)))


def _write_steps(root, times, counts, data_offsets):
    """The ``Steps`` group: one part per frame, each frame's offsets into the datasets."""
    steps = root.create_group("Steps")
    steps.attrs["NSteps"] = len(times)
    counts = np.asarray(counts, dtype=np.int64)
    before = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    steps["Values"] = np.asarray(times, dtype=np.float64)
    steps["PartOffsets"] = np.arange(len(times), dtype=np.int64)
    steps["NumberOfParts"] = np.ones(len(times), dtype=np.int64)
    steps["PointOffsets"] = before
    steps["CellOffsets"] = before[:, None]
    steps["ConnectivityIdOffsets"] = before[:, None]
    offsets = steps.create_group("PointDataOffsets")
    for name, values in data_offsets.items():
        offsets[name] = np.asarray(values, dtype=np.int64)
    for name in ("NumberOfPoints", "NumberOfCells", "NumberOfConnectivityIds"):
        root[name] = counts


def _write_frames(root, frames, progress):
    """Append every frame; returns (times, point counts, point-data offsets by name)."""
    from solver.core.progress import progress_bar

    growing, times, counts, data_offsets = {}, [], [], {}
    point_data_group = root.create_group("PointData")
    with progress_bar(len(frames["indices"]), "export-vtk (vtkhdf)", "frame",
                      enabled=progress) as bar:
        for k, position, point_data in frames["iterator"]:
            position = vector3(position)
            n = len(position)
            if not growing:
                growing["Points"] = _Growing(root, "Points", position.dtype, 3)
                for name in ("Connectivity", "Offsets"):
                    growing[name] = _Growing(root, name, np.int64)
                growing["Types"] = _Growing(root, "Types", np.uint8)
            growing["Points"].append(position)
            growing["Connectivity"].append(np.arange(n, dtype=np.int64))
            growing["Offsets"].append(np.arange(n + 1, dtype=np.int64))
            growing["Types"].append(np.ones(n, dtype=np.uint8))  # VTK_VERTEX
            for name, values in point_data.items():
                values = vector3(values) if np.ndim(values) == 2 else np.asarray(values)
                if name not in growing:
                    growing[name] = _Growing(point_data_group, name, values.dtype,
                                             None if values.ndim == 1 else values.shape[1])
                data_offsets.setdefault(name, []).append(growing[name].append(values))
            times.append(frames["time"][k])
            counts.append(n)
            bar.update(1)
    return times, counts, data_offsets


def write_vtkhdf(ds, path, *, fields=None, eps_A=0.5, method="corrected", frames=None,
                 progress=True, overwrite=True):
    """Write a history as one temporal VTKHDF UnstructuredGrid (``.vtkhdf``).

    Parameters
    ----------
    ds : xarray.Dataset
        A history (:func:`flowstruct.open_history`, lazy with ``chunks={"time": 1}``), or
        a reader's Dataset.
    path : path
        The ``.vtkhdf`` file; written atomically (a temporary file renamed when complete).
    fields, eps_A, method, frames, progress
        As :func:`flowstruct.export.vtk.export_vtk` (``fields``: exactly those point data).
    overwrite : bool
        Replace an existing ``path`` (else OutputExistsError, before any work).

    Returns
    -------
    pathlib.Path

    Notes
    -----
    Every particle that exists in a frame is in that frame's part (the walls too: one
    dataset per quantity cannot share rows between frames; HDF5's shuffle + gzip keeps
    their repeats small). Particles absent from a frame (NaN position) are left out.
    """
    from pathlib import Path

    import h5py

    from solver.core.output_guard import atomic_output

    from ..io.checks import check_analysis, check_dataset, refuse_overwrite
    from .vtk import DERIVED_FIELDS, frames_point_data, parse_fields

    fields = parse_fields(fields)
    check_analysis([eps_A], 1, method)
    if any(f in DERIVED_FIELDS for f in fields):
        check_dataset(ds)
    path = Path(path)
    source = ds.encoding.get("source")
    refuse_overwrite([path], [source] if source else [], overwrite=overwrite)
    n_time = ds.sizes["time"]
    indices = list(range(n_time)) if frames is None else [int(k) % n_time for k in frames]
    iterator = frames_point_data(ds, fields, eps_A=eps_A, method=method, indices=indices)
    with atomic_output(path, overwrite=overwrite) as temporary, \
            h5py.File(temporary, "w") as f:
        root = f.create_group("VTKHDF")
        root.attrs["Version"] = np.array(VERSION, dtype=np.int64)
        _type_attribute(root, "UnstructuredGrid")
        times, counts, data_offsets = _write_frames(
            root, {"indices": indices, "iterator": iterator,
                   "time": np.asarray(ds.time.values, dtype=np.float64)}, progress)
        _write_steps(root, times, counts, data_offsets)
    return path
