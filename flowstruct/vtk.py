"""VTK export for ParaView: one binary VTU point file per frame and a ``.pvd`` time series.

:func:`export_vtk` writes every frame of a history (any Dataset shaped like
:func:`flowstruct.open_history`'s, so also :func:`flowstruct.open_pysph` and
:func:`flowstruct.open_dualsphysics` output) as a VTK XML UnstructuredGrid
(``<stem>_NNNN.vtu``: the particles as vertex cells, data as raw appended binary,
little-endian, UInt64 headers) plus ``<stem>.pvd``, the collection ParaView opens as one
time series. Derived fields are computed on the way, frame by frame, with the chain of
``flowstruct analyse`` (:mod:`flowstruct.analyse`): the VGT (eq. 27 or its corrected
form), smoothed (eq. 28) and normalised (eq. 29), its invariants P, Q, R and Delta
(eqs. 3-20) and the flow class (Fig. 9); vorticity is that of the unnormalised,
unsmoothed VGT (s-1).

:func:`write_xdmf` writes an XDMF description beside a history so that ParaView's XDMF
reader opens the netCDF-4 (HDF5) file itself, without a copy.

The writer is numpy and the standard library only; ``tests/flowstruct_tests/test_vtk.py`` reads the files
back with meshio.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

#: Fields --fields can name. Plain fields come from the history; the others are derived.
PLAIN_FIELDS = ("velocity", "density", "pressure", "mass", "kind", "particle")
DERIVED_FIELDS = ("P", "Q", "R", "Delta", "class", "vorticity", "vgt_valid", "structure",
                  "track")
DEFAULT_FIELDS = ("velocity", "density", "pressure", "kind", "particle", "P", "Q", "R",
                  "Delta", "class", "vorticity")

_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
              np.dtype(np.int8): "Int8", np.dtype(np.uint8): "UInt8"}


def _vector3(values):
    """(n, d) -> (n, 3): ParaView's vectors have three components (2D: z = 0)."""
    values = np.asarray(values)
    if values.ndim == 2 and values.shape[1] < 3:
        values = np.concatenate([values, np.zeros((values.shape[0], 3 - values.shape[1]),
                                                  dtype=values.dtype)], axis=1)
    return values


def write_vtu(path, points, point_data, *, overwrite=True):
    """Write one VTK XML UnstructuredGrid of vertex cells with raw appended binary data.

    Parameters
    ----------
    path : path
        Written atomically (:func:`flowstruct.checks.atomic_file`).
    points : ndarray (n, 2 or 3)
    point_data : dict name -> ndarray (n,) or (n, components); float64/float32/int64/
        int32/int8/uint8 (bool is written as UInt8).
    overwrite : bool
        Replace an existing ``path`` (else OutputExistsError).
    """
    points = np.ascontiguousarray(_vector3(np.asarray(points, dtype=np.float64)))
    n = points.shape[0]
    blocks, headers = [], []
    offset = 0

    def add(values, attributes):
        nonlocal offset
        values = np.asarray(values)
        if values.dtype == bool:
            values = values.astype(np.uint8)
        if values.dtype not in _VTK_TYPES:
            values = values.astype(np.float64)
        raw = np.ascontiguousarray(values).astype(values.dtype.newbyteorder("<"),
                                                  copy=False).tobytes()
        components = 1 if values.ndim == 1 else values.shape[1]
        headers.append(
            f'<DataArray type="{_VTK_TYPES[np.dtype(values.dtype.name)]}" {attributes}'
            f'NumberOfComponents="{components}" format="appended" offset="{offset}"/>')
        blocks.append(np.uint64(len(raw)).tobytes() + raw)
        offset += 8 + len(raw)

    point_headers = []
    for name, values in point_data.items():
        values = np.asarray(values)
        if values.shape[0] != n:
            raise ValueError(f"point data {name!r} has {values.shape[0]} rows, points {n}")
        add(_vector3(values) if values.ndim == 2 else values, f"Name={quoteattr(name)} ")
        point_headers.append(headers.pop())
    add(points, 'Name="Points" ')
    points_header = headers.pop()
    add(np.arange(n, dtype=np.int64), 'Name="connectivity" ')
    add(np.arange(1, n + 1, dtype=np.int64), 'Name="offsets" ')
    add(np.ones(n, dtype=np.uint8), 'Name="types" ')  # VTK_VERTEX
    cell_headers = headers[-3:]
    xml = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n'
        '  <UnstructuredGrid>\n'
        f'    <Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n'
        '      <PointData>\n' + "".join(f"        {h}\n" for h in point_headers)
        + '      </PointData>\n'
        '      <Points>\n'
        f'        {points_header}\n'
        '      </Points>\n'
        '      <Cells>\n' + "".join(f"        {h}\n" for h in cell_headers)
        + '      </Cells>\n'
        '    </Piece>\n'
        '  </UnstructuredGrid>\n'
        '  <AppendedData encoding="raw">\n   _')
    from .checks import atomic_file

    with atomic_file(path, overwrite=overwrite) as out:
        out.write(xml.encode())
        out.writelines(blocks)
        out.write(b"\n  </AppendedData>\n</VTKFile>\n")


def write_pvd(path, entries, *, overwrite=True):
    """Write a ParaView collection: ``entries`` is a list of (time, file name relative to
    the .pvd); atomically, replacing an existing ``path`` only with ``overwrite``."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             '  <Collection>']
    lines += [f'    <DataSet timestep="{time!r}" group="" part="0" file={quoteattr(name)}/>'
              for time, name in entries]
    lines += ['  </Collection>', '</VTKFile>', '']
    from .checks import atomic_file

    with atomic_file(path, "w", overwrite=overwrite) as out:
        out.write("\n".join(lines))


def parse_fields(fields):
    """The field names of ``fields`` (a list or comma-separated text), checked, in order,
    without repeats; None gives :data:`DEFAULT_FIELDS`."""
    if fields is None:
        return list(DEFAULT_FIELDS)
    if isinstance(fields, str):
        fields = [f.strip() for f in fields.split(",") if f.strip()]
    known = PLAIN_FIELDS + DERIVED_FIELDS
    unknown = [f for f in fields if f not in known]
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; choose from {', '.join(known)}")
    return list(dict.fromkeys(fields))


def _derived(ds, fields, eps_A, method):
    """The lazy derived variables that ``fields`` asks for, as a dict name -> DataArray."""
    wanted = [f for f in fields if f in DERIVED_FIELDS]
    if not wanted:
        return {}
    from .classify import classify_flow
    from .criteria import vorticity
    from .invariants import invariants
    from .vgt import normalise_vgt, smooth_vgt, velocity_gradient

    A = velocity_gradient(ds, method=method)
    out = {}
    if "vorticity" in wanted:
        out["vorticity"] = vorticity(A)
    if "vgt_valid" in wanted:
        out["vgt_valid"] = A.vgt_valid
    if any(f in wanted for f in ("P", "Q", "R", "Delta", "class")):
        inv = invariants(normalise_vgt(smooth_vgt(A, ds, eps_A)))
        for name in ("P", "Q", "R", "Delta"):
            if name in wanted:
                if name not in inv:
                    continue  # R is 3D only
                out[name] = inv[name]
        if "class" in wanted:
            out["class"] = classify_flow(inv)
    if "structure" in wanted or "track" in wanted:
        out.update(_structure_fields(ds, A, wanted, eps_A, method))
    return out


def _structure_fields(ds, A, wanted, eps_A, method):
    """``structure`` (the rotation structure a particle is in, -1: none; lazy) and ``track``
    (its track over the whole history, which needs every frame's labels first)."""
    from .structure_labels import label_structures
    from .structure_tracks import particle_tracks, track_structures
    from .vgt import smooth_vgt

    smoothed = smooth_vgt(A, ds, eps_A) if eps_A else A  # what label_structures classifies
    labels = label_structures(ds, "rotation", eps_A=eps_A, method=method, vgt=smoothed)
    out = {"structure": labels}
    if "track" in wanted:
        labels = labels.compute()
        out = {"structure": labels,
               "track": particle_tracks(labels, track_structures(ds, labels))}
    return {name: value for name, value in out.items() if name in wanted}


def export_vtk(ds, out_dir, *, fields=None, eps_A=0.5, method="corrected", stem="frame",
               frames=None, progress=True, overwrite=True):
    """Write a history as one VTU file per frame plus a ``.pvd`` time series.

    Parameters
    ----------
    ds : xarray.Dataset
        A history (:func:`flowstruct.open_history`, ideally lazy with
        ``chunks={"time": 1}``, or a reader's Dataset).
    out_dir : path
        Created if needed; gets ``<stem>_NNNN.vtu`` and ``<stem>.pvd``.
    stem : str
        File-name stem; made one plain name (characters other than letters, digits and
        ``._+-`` become ``_``, no ``..``, no leading dot), so the files stay in ``out_dir``.
    fields : str or list of str, optional
        Point data to write (comma-separated or a list), from :data:`PLAIN_FIELDS`
        (velocity, density, pressure, mass, kind, particle: the id) and
        :data:`DERIVED_FIELDS` (P, Q, R (3D), Delta of the smoothed, normalised VGT as
        ``flowstruct analyse`` computes them; ``class``, the Fig. 9 flow class, -1 where
        undefined; vorticity (a vector in 3D, omega_z in 2D); vgt_valid; ``structure``, the
        rotation structure a particle is in, and ``track``, that structure's track, -1
        for none, see :func:`flowstruct.label_structures`). Default
        :data:`DEFAULT_FIELDS`.
    eps_A : float
        Smoothing coefficient of eq. 28.
    method : {"corrected", "sph"}
        The VGT estimate.
    frames : sequence of int, optional
        Frame indices to write (default all).
    progress : bool
        A tqdm progress bar on stderr.
    overwrite : bool
        Replace files that exist (``flowstruct export-vtk`` passes ``--overwrite``, default
        off there); without it an existing one is refused before any is written
        (OutputExistsError). Never over the history the Dataset was read from (ValueError).

    Returns
    -------
    pathlib.Path
        The ``.pvd`` file. Particles absent from a frame (NaN position) are left out of
        that frame's file. Each file is written atomically.
    """
    from tqdm.auto import tqdm

    from solver.core.output_guard import check_folder

    from .checks import check_analysis, check_dataset, contained, refuse_overwrite, safe_name

    fields = parse_fields(fields)
    check_analysis([eps_A], 1, method)
    if any(f in DERIVED_FIELDS for f in fields):
        check_dataset(ds)  # the kernel and h the VGT needs, as analyse checks them
    out_dir = check_folder(out_dir, "out_dir")
    # The stem often comes from a file name: one plain name, inside out_dir.
    stem = safe_name(stem)
    n_time = ds.sizes["time"]
    width = max(4, len(str(n_time - 1)))
    indices = range(n_time) if frames is None else [int(k) % n_time for k in frames]
    source = ds.encoding.get("source")  # never over the history it reads
    refuse_overwrite([out_dir / f"{stem}.pvd", *(out_dir / f"{stem}_{k:0{width}d}.vtu"
                                               for k in indices)],
                     [source] if source else [], overwrite=overwrite)
    out_dir.mkdir(parents=True, exist_ok=True)
    pvd = contained(out_dir, f"{stem}.pvd")
    derived = _derived(ds, fields, eps_A, method)
    entries = []
    for k in tqdm(indices, desc="export-vtk", unit="frame", disable=not progress,
                  file=sys.stderr):
        frame = ds.isel(time=k)
        arrays = {"position": frame.position}
        for name in fields:
            if name in ("velocity", "density", "pressure"):
                arrays[name] = frame[name]
            elif name in ("mass", "kind"):
                arrays[name] = ds[name]
            elif name in derived:
                arrays[name] = derived[name].isel(time=k)
        import dask

        computed = dask.compute({n: a.data for n, a in arrays.items()})[0]
        position = np.asarray(computed.pop("position"))
        exists = np.all(np.isfinite(position), axis=1)
        point_data = {}
        for name in fields:
            if name == "particle":
                point_data[name] = np.asarray(ds.particle.values, dtype=np.int64)[exists]
            elif name in computed:
                values = np.asarray(computed[name])[exists]
                if name == "class":
                    values = values.astype(np.int8)
                point_data[name] = values
        file_name = f"{stem}_{k:0{width}d}.vtu"
        write_vtu(contained(out_dir, file_name), position[exists], point_data,
                  overwrite=overwrite)
        entries.append((float(ds.time.values[k]), file_name))
    write_pvd(pvd, entries, overwrite=overwrite)
    return pvd


# -- XDMF beside a history -------------------------------------------------------------------


def write_xdmf(history, out=None, *, overwrite=True):
    """Write an XDMF file that lets ParaView open a particle history in place.

    The history's on-disk layout (data_schema.md) is CF trajectories: every per-frame
    variable is an HDF5 dataset ``(obs, trajectory)``. The XDMF describes each frame as a
    Polyvertex grid whose coordinates and attributes are hyperslabs (row ``obs = k``) of
    those datasets, so nothing is copied. Particles absent from a frame have NaN
    coordinates there.

    Parameters
    ----------
    history : path
        A particle-history netCDF-4 file.
    out : path, optional
        Default: the history's path with ``.xdmf``.
    overwrite : bool
        Replace an existing ``out`` (else OutputExistsError, before anything is read).

    Returns
    -------
    pathlib.Path
    """
    import h5py

    from .checks import atomic_file, check_input_file, refuse_overwrite

    history = Path(history)
    out = Path(out) if out is not None else history.with_suffix(".xdmf")
    refuse_overwrite([out], [history], overwrite=overwrite)
    check_input_file(history)  # a FIFO would block h5py's open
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
        dtype = {4: "4", 8: "8"}[f["x"].dtype.itemsize]
        attributes = [name for name in ("density", "pressure") if name in f]
        vectors = ["vx", "vy", "vz"] if three_d else ["vx", "vy"]
    # The path is text of an XML element: escaped (a name may hold <, & or ").
    ref = escape(os.path.relpath(history, out.parent))

    def slab(name, k):
        return (
            f'<DataItem ItemType="HyperSlab" Dimensions="1 {n_particle}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 2" Format="XML">{k} 0 1 1 1 {n_particle}</DataItem>'
            f'<DataItem Dimensions="{n_obs} {n_particle}" NumberType="Float" '
            f'Precision="{dtype}" Format="HDF">{ref}:/{name}</DataItem></DataItem>')

    grids = []
    for k in range(n_obs):
        t = float(time[k]) if np.isfinite(time[k]) else float(k)
        coords = ["x", "y", "z"] if three_d else ["x", "y"]
        geometry = "X_Y_Z" if three_d else "X_Y"
        attrs = "".join(
            f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
            f"{slab(name, k)}</Attribute>" for name in attributes)
        attrs += (
            '<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
            f'<DataItem ItemType="Function" Function="JOIN({", ".join(f"${i}" for i in range(len(vectors)))})" '
            f'Dimensions="{n_particle} {len(vectors)}">'
            + "".join(slab(v, k) for v in vectors) + "</DataItem></Attribute>")
        grids.append(
            f'<Grid Name="frame_{k}" GridType="Uniform"><Time Value="{t!r}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n_particle}"/>'
            f'<Geometry GeometryType="{geometry}">' + "".join(slab(c, k) for c in coords)
            + f"</Geometry>{attrs}</Grid>")
    text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="history" GridType="Collection" CollectionType="Temporal">'
            + "\n".join(grids) + "</Grid></Domain></Xdmf>\n")
    with atomic_file(out, "w", overwrite=overwrite) as f:
        f.write(text)
    return out
