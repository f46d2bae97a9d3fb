"""VTK export for ParaView: compressed VTU point files per frame, the walls once, a ``.pvd``.

:func:`export_vtk` writes every frame of a history (any Dataset shaped like
:func:`flowstruct.open_history`'s, so also :func:`flowstruct.open_pysph` and
:func:`flowstruct.open_dualsphysics` output) as a VTK XML UnstructuredGrid
(``<stem>_NNNN.vtu``: the particles as vertex cells, zlib-compressed appended binary in
the history's precision, :mod:`flowstruct.export.vtu`) plus ``<stem>.pvd``, the collection
ParaView opens as one time series. The static particles of a compact history (the walls,
``static_kinds``, ``data_schema.md``) are written once, to ``<stem>_walls.vtu``, listed in
the ``.pvd`` as a second part at every time. Derived fields are computed on the way, frame
by frame, with the chain of ``flowstruct analyse`` (:mod:`flowstruct.batch.analyse`): the VGT
(eq. 27 or its corrected form), smoothed (eq. 28) and normalised (eq. 29), its invariants
P, Q, R and Delta (eqs. 3-20) and the flow class (Fig. 9); vorticity is that of the
unnormalised, unsmoothed VGT (s-1). See ``docs/method.md`` and ``docs/guide/paraview.md``.

:func:`write_xdmf` (:mod:`flowstruct.export.xdmf`) writes an XDMF description beside a history so
that ParaView's XDMF reader opens the netCDF-4 (HDF5) file itself, without a copy;
:func:`flowstruct.export.vtkhdf.write_vtkhdf` one VTKHDF time-series file.

The writers are numpy and the standard library only; ``tests/flowstruct_tests/export/test_vtk.py``
and ``test_vtk_lean.py`` read the files back with meshio.
"""

from __future__ import annotations

import numpy as np

from .vtu import write_pvd, write_vtu  # noqa: F401  (public here since the first version)
from .xdmf import write_xdmf  # noqa: F401  (public here since the first version)
from .. import api, eulerian, gradients, structures  # noqa: F401  (they declare the fields)
from ..api import public

#: Fields --fields can name. Plain fields come from the history; the others are derived,
#: each declared by the public function that gives it (``@public(fields=...)``:
#: :func:`flowstruct.invariants`, :func:`flowstruct.classify_flow`, ...).
PLAIN_FIELDS = ("velocity", "density", "pressure", "mass", "kind", "particle")
DERIVED_FIELDS = api.fields()
DEFAULT_FIELDS = ("velocity", "density", "pressure", "kind", "particle", "P", "Q", "R",
                  "Delta", "class", "vorticity")
#: How the static particles are written: once (``<stem>_walls.vtu``) or in every frame.
WALLS = ("once", "frames")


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
    from ..eulerian.classify import classify_flow
    from ..eulerian.criteria import vorticity
    from ..eulerian.invariants import invariants
    from ..gradients import normalise_vgt, smooth_vgt, velocity_gradient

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
    from ..structures.labels import label_structures
    from ..structures.tracks import particle_tracks, track_structures
    from ..gradients import smooth_vgt

    smoothed = smooth_vgt(A, ds, eps_A) if eps_A else A  # what label_structures classifies
    labels = label_structures(ds, "rotation", eps_A=eps_A, method=method, vgt=smoothed)
    out = {"structure": labels}
    if "track" in wanted:
        labels = labels.compute()
        out = {"structure": labels,
               "track": particle_tracks(labels, track_structures(ds, labels))}
    return {name: value for name, value in out.items() if name in wanted}


def cli_fields(fields=None, only_fields=None):
    """The fields of ``export-vtk``: ``--fields`` adds to :data:`DEFAULT_FIELDS`,
    ``--only-fields`` replaces them (giving both is refused)."""
    if fields is not None and only_fields is not None:
        raise ValueError("give --fields (added to the defaults) or --only-fields (instead "
                         "of them), not both")
    if only_fields is not None:
        chosen = parse_fields(only_fields)
        if not chosen:
            raise ValueError("--only-fields names no field")
        return chosen
    return parse_fields(list(DEFAULT_FIELDS) + (parse_fields(fields) if fields else []))


def float_dtype(ds):
    """The fields' precision: float32 where the history stores its fields (velocity,
    density, pressure: ``output_precision``, data_schema.md) as float32, else float64.
    Positions keep their own dtype (:func:`_position_dtype`)."""
    stored = ds.velocity.dtype if "velocity" in ds else ds.position.dtype
    return np.dtype(np.float32) if stored == np.float32 else np.dtype(np.float64)


def _position_dtype(ds):
    return np.dtype(np.float32) if ds.position.dtype == np.float32 else np.dtype(np.float64)


def static_mask(ds):
    """The static particles (kinds in the ``static_kinds`` attribute of a compact history,
    stored once: data_schema.md, *Static particles*); all False without the attribute."""
    kinds = np.atleast_1d(ds.attrs.get("static_kinds", ())).astype(np.int64)
    if kinds.size == 0 or "kind" not in ds:
        return np.zeros(ds.sizes["particle"], dtype=bool)
    return np.isin(np.asarray(ds.kind.values), kinds)


def output_names(stem, n_time, indices=None, *, walls=False):
    """The file names :func:`export_vtk` writes in its folder: frames (``indices``,
    default all), the walls' file where there is one, and the ``.pvd`` last."""
    width = max(4, len(str(n_time - 1)))
    indices = range(n_time) if indices is None else indices
    names = [f"{stem}_{k:0{width}d}.vtu" for k in indices]
    return names + ([f"{stem}_walls.vtu"] if walls else []) + [f"{stem}.pvd"]


def _frame_point_data(ds, k, fields, derived, dtype, rows):
    """Frame k's position and point data for the particles ``rows`` (a boolean mask ANDed
    with "exists": a finite position), floats in ``dtype``; returns (position, data)."""
    import dask

    frame = ds.isel(time=k)
    arrays = {"position": frame.position}
    for name in fields:
        if name in ("velocity", "density", "pressure"):
            arrays[name] = frame[name]
        elif name in ("mass", "kind"):
            arrays[name] = ds[name]
        elif name in derived:
            arrays[name] = derived[name].isel(time=k)
    computed = dask.compute({n: a.data for n, a in arrays.items()})[0]
    position = np.asarray(computed.pop("position"))
    keep = rows & np.all(np.isfinite(position), axis=1)
    point_data = {}
    for name in fields:
        if name == "particle":
            point_data[name] = np.asarray(ds.particle.values, dtype=np.int64)[keep]
        elif name in computed:
            values = np.asarray(computed[name])[keep]
            if name == "class":
                values = values.astype(np.int8)
            elif values.dtype.kind == "f":
                values = values.astype(dtype, copy=False)
            point_data[name] = values
    return position[keep].astype(_position_dtype(ds), copy=False), point_data


def frames_point_data(ds, fields, *, eps_A=0.5, method="corrected", indices=None,
                      rows=None):
    """Yield (k, position, point data) of each frame ``indices`` (default all) for the
    particles ``rows`` (default all), derived fields computed lazily frame by frame
    (:func:`export_vtk`'s fields); positions in their stored dtype, the other floats in
    the fields' (:func:`float_dtype`).
    """
    fields = parse_fields(fields)
    derived = _derived(ds, fields, eps_A, method)
    dtype = float_dtype(ds)
    rows = np.ones(ds.sizes["particle"], dtype=bool) if rows is None else rows
    indices = range(ds.sizes["time"]) if indices is None else indices
    for k in indices:
        yield (k, *_frame_point_data(ds, k, fields, derived, dtype, rows))


def _write_walls(ds, path, fields, static, *, overwrite, compress):
    """The static particles once: frame 0's position and their plain fields (their
    density and pressure are frame 0's: the per-frame values need ``walls="frames"``);
    derived fields are left out (undefined outside the fluid)."""
    plain = [f for f in fields if f in PLAIN_FIELDS]
    _, position, point_data = next(frames_point_data(ds, plain, indices=[0], rows=static))
    write_vtu(path, position, point_data, overwrite=overwrite, compress=compress)


@public(accessor="dataset")
def export_vtk(ds, out_dir, *, fields=None, eps_A=0.5, method="corrected", stem="frame",
               frames=None, progress=True, overwrite=True, walls="once", compress=True):
    """Write a history as one VTU file per frame plus a ``.pvd`` time series.

    Parameters
    ----------
    ds : xarray.Dataset
        A history (:func:`flowstruct.open_history`, ideally lazy with
        ``chunks={"time": 1}``, or a reader's Dataset).
    out_dir : path
        Created if needed; gets ``<stem>_NNNN.vtu``, ``<stem>_walls.vtu`` (static
        particles, see ``walls``) and ``<stem>.pvd``.
    stem : str
        File-name stem; made one plain name (characters other than letters, digits and
        ``._+-`` become ``_``, no ``..``, no leading dot), so the files stay in ``out_dir``.
    fields : str or list of str, optional
        Exactly the point data to write (comma-separated or a list), from
        :data:`PLAIN_FIELDS` (velocity, density, pressure, mass, kind, particle: the id)
        and :data:`DERIVED_FIELDS` (P, Q, R (3D), Delta of the smoothed, normalised VGT as
        ``flowstruct analyse`` computes them; ``class``, the Fig. 9 flow class, -1 where
        undefined; vorticity (a vector in 3D, omega_z in 2D); vgt_valid; ``structure``, the
        rotation structure a particle is in, and ``track``, that structure's track, -1
        for none, see :func:`flowstruct.label_structures`). Default
        :data:`DEFAULT_FIELDS`. (The command line's ``--fields`` adds to the defaults,
        ``--only-fields`` replaces them: :func:`cli_fields`.)
    eps_A : float
        Smoothing coefficient of eq. 28.
    method : {"corrected", "sph"}
        The VGT estimate.
    frames : sequence of int, optional
        Frame indices to write (default all).
    progress : bool
        A progress bar on stderr (:func:`solver.core.progress.progress_bar`: tqdm on a
        terminal, plain lines in a log).
    overwrite : bool
        Replace files that exist (``flowstruct export-vtk`` passes ``--overwrite``, default
        off there); without it an existing one is refused before any is written
        (OutputExistsError). Never over the history the Dataset was read from (ValueError).
    walls : {"once", "frames"}
        "once" (default): the static particles of a compact history (``static_kinds``)
        go to ``<stem>_walls.vtu``, written once and listed at every time as part 1 of the
        ``.pvd`` (with frame 0's density and pressure); "frames": in every frame's file,
        with each frame's density and pressure. A Dataset without ``static_kinds`` has
        every particle in every frame either way.
    compress : bool
        zlib-compressed arrays (default); False: raw.

    Returns
    -------
    pathlib.Path
        The ``.pvd`` file. Particles absent from a frame (NaN position) are left out of
        that frame's file. Floats are written in the history's precision: positions in
        theirs (``precision``), velocity, density, pressure and the derived fields in the
        fields' (``output_precision``: float32 for ``output.precision = "float32"``).
        Each file is written atomically.
    """
    from solver.core.output_guard import check_folder
    from solver.core.progress import progress_bar

    from ..io.checks import check_analysis, check_dataset, contained, refuse_overwrite, safe_name

    fields = parse_fields(fields)
    check_analysis([eps_A], 1, method)
    if walls not in WALLS:
        raise ValueError(f"walls={walls!r}: expected one of {', '.join(WALLS)}")
    if any(f in DERIVED_FIELDS for f in fields):
        check_dataset(ds)  # the kernel and h the VGT needs, as analyse checks them
    out_dir = check_folder(out_dir, "out_dir")
    # The stem often comes from a file name: one plain name, inside out_dir.
    stem = safe_name(stem)
    n_time = ds.sizes["time"]
    indices = range(n_time) if frames is None else [int(k) % n_time for k in frames]
    static = static_mask(ds) if walls == "once" else np.zeros(ds.sizes["particle"], bool)
    names = output_names(stem, n_time, indices, walls=bool(static.any()))
    source = ds.encoding.get("source")  # never over the history it reads
    # The .pvd first: a refusal names the file ParaView opens.
    refuse_overwrite([out_dir / name for name in names[-1:] + names[:-1]],
                     [source] if source else [], overwrite=overwrite)
    out_dir.mkdir(parents=True, exist_ok=True)
    if static.any():
        _write_walls(ds, contained(out_dir, names[-2]), fields, static,
                     overwrite=overwrite, compress=compress)
    entries = []
    with progress_bar(len(indices), "export-vtk", "frame", enabled=progress) as bar:
        for (k, position, point_data), name in zip(
                frames_point_data(ds, fields, eps_A=eps_A, method=method, indices=indices,
                                  rows=~static), names):
            write_vtu(contained(out_dir, name), position, point_data, overwrite=overwrite,
                      compress=compress)
            time = float(ds.time.values[k])
            entries.append((time, name, 0, "particles"))
            if static.any():
                entries.append((time, names[-2], 1, "walls"))
            bar.update(1)
    pvd = contained(out_dir, names[-1])
    write_pvd(pvd, entries, overwrite=overwrite)
    return pvd
