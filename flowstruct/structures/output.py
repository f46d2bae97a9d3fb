"""One call from a history to its structures on disk: labels, properties and tracks in one
CF-style netCDF file, and a figure of the tracks (the logic of ``flowstruct structures``).
"""

from __future__ import annotations

import datetime
import os

import numpy as np
import xarray as xr

from solver.core import schema
from solver.core.output_guard import atomic_output
from solver.core.progress import progress_bar

from ..batch.reduce import zlib_encoding
from .labels import _vgt, label_structures
from .properties import structure_properties
from .tracks import track_structures
from ..api import public


def _per_frame(ds, kind, options):
    """Labels and properties frame by frame: each frame's VGT is estimated once and serves
    the classification, the sense of rotation and the measurements. ``options["progress"]``:
    show the frames done (:func:`solver.core.progress.progress_bar`)."""
    labels, props = [], []
    bar = progress_bar(ds.sizes["time"], "structures", "frame", enabled=options["progress"])
    with bar:
        for t in range(ds.sizes["time"]):
            labels_t, props_t = _one_frame(ds.isel(time=[t]).load(), kind, options)
            labels.append(labels_t)
            props.append(props_t)
            bar.update(1)
    labels = xr.concat(labels, dim="time")
    props = xr.concat(props, dim="time", join="outer", data_vars="all",
                      combine_attrs="override")
    props["n_particles"] = props.n_particles.fillna(0).astype(np.int64)
    props["n_particles"].attrs = {"long_name": "number of particles in the structure",
                                  "units": "1"}
    return labels, props


def _one_frame(frame, kind, options):
    """(labels, properties) of one loaded frame, from one VGT estimate."""
    A = _vgt(frame, options["eps_A"], options["method"])
    lab = label_structures(frame, kind, eps_A=options["eps_A"], method=options["method"],
                           vgt=A, min_particles=options["min_particles"]).compute()
    return lab, structure_properties(frame, lab, vgt=A)


@public
def write_structures(history, out, kind="rotation", *, eps_A=0.5, method="corrected",
                     min_particles=None, threshold=0.5, figure=True, overwrite=True,
                     progress=True):
    """Label, measure and track the structures of a history; write them to ``out``.

    Parameters
    ----------
    history : str, os.PathLike or xarray.Dataset
        A particle history (opened lazily, one frame at a time) or a Dataset.
    out : str or os.PathLike
        The netCDF file to write (netCDF-4).
    kind, eps_A, method, min_particles :
        As :func:`flowstruct.label_structures`.
    threshold :
        As :func:`flowstruct.track_structures`.
    figure : bool or path
        Also draw :func:`flowstruct.plot.structures.plot_structure_tracks` to ``out`` with
        the suffix ``.png`` (True) or to the path given.
    overwrite : bool
        Replace ``out`` and the figure if they exist (``flowstruct structures`` passes
        ``--overwrite``, default off there); without it an existing one is refused before
        any work (OutputExistsError). Neither may be the history (ValueError) or each
        other. Both are written atomically; a missing folder is created.
    progress : bool
        The frames labelled, on stderr: tqdm on a terminal, a plain line every 10% or 30 s
        in a log (:func:`solver.core.progress.progress_bar`; ``--no-progress``).

    Returns
    -------
    dict
        ``{"structures": out, "figure": path or None}``. The file holds
        ``structure_label (time, particle)``, every variable of
        :func:`flowstruct.structure_properties` and of :func:`flowstruct.track_structures`,
        and global attributes ``Conventions``, ``title``, ``source``, ``history`` and the
        options used.
    """
    from ..io.checks import refuse_overwrite, save_figure
    from ..io import open_history

    figure_path = None
    if figure:
        figure_path = os.fspath(figure) if not isinstance(figure, bool) else (
            os.path.splitext(os.fspath(out))[0] + ".png")
    source = history.encoding.get("source") if isinstance(history, xr.Dataset) else history
    refuse_overwrite({"out": out, "figure": figure_path}, [source] if source else [],
                     overwrite=overwrite)
    if isinstance(history, xr.Dataset):
        from ..io.checks import check_dataset

        check_dataset(history)  # what open_history checks in a file (flowstruct.io.checks)
    ds = history if isinstance(history, xr.Dataset) else open_history(history, chunks={"time": 1})
    options = {"eps_A": eps_A, "method": method, "min_particles": min_particles,
               "progress": progress}
    labels, props = _per_frame(ds, kind, options)
    tracks = track_structures(ds, labels, threshold=threshold)
    # "override": each variable keeps its own attributes ("drop" would drop those too).
    result = xr.merge([props, tracks], combine_attrs="override")
    result["structure_label"] = labels.drop_vars(
        [c for c in labels.coords if c not in ("time", "particle")])
    result["structure_label"].attrs = labels.attrs
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    source = ds.attrs.get("title", "") if isinstance(history, xr.Dataset) else os.fspath(history)
    result.attrs = {
        "Conventions": "CF-1.11",
        "title": f"{labels.attrs['kind']} structures of {source}",
        "source": "flowstruct.write_structures",
        "history": f"{stamp} flowstruct.write_structures",
        "kind": labels.attrs["kind"], "eps_A": float(eps_A), "method": method,
        "min_particles": labels.attrs["min_particles"],
        "link_radius": labels.attrs["link_radius"],
        "overlap": tracks.attrs["overlap"], "overlap_threshold": float(threshold),
    }
    _clean_attrs(result)
    _describe_coordinates(result)
    # Coordinates carry no fill value (CF 2.5.1); the data keep xarray's NaN fill.
    encoding = zlib_encoding(result)  # the history's codec (data_schema.md)
    for name in result.coords:
        encoding[name] = {**encoding.get(name, {}), "_FillValue": None}
    with atomic_output(out, overwrite=overwrite) as temporary:
        result.to_netcdf(temporary, encoding=encoding)
    if figure_path is not None:
        import matplotlib.pyplot as plt

        from ..plot.structures import plot_structure_tracks

        fig = plot_structure_tracks(props, tracks)
        save_figure(fig, figure_path, overwrite=overwrite, dpi=120)
        plt.close(fig)
    if not isinstance(history, xr.Dataset):
        ds.close()
    return {"structures": os.fspath(out), "figure": figure_path}


def _describe_coordinates(ds):
    """CF attributes of the coordinates; time as the history writes it (data_schema.md)."""
    ds["time"].attrs = {"long_name": "simulated time of the frame", "units": schema.TIME_UNITS,
                        "comment": "seconds since the start of the run (a duration)"}
    names = {"structure": "structure index in the frame (labels by decreasing size)",
             "axis": "principal axis index (largest first)", "track_id": "track id",
             "space": "spatial component", "particle": "particle id"}
    for name, long_name in names.items():
        if name in ds.coords:
            ds[name].attrs = {"long_name": long_name}
    if "particle" in ds.coords:
        ds["particle"].attrs["cf_role"] = "trajectory_id"


def _clean_attrs(ds):
    """netCDF attributes must be numbers, strings or arrays of them: bools become ints."""
    for var in list(ds.variables.values()) + [ds]:
        for key, value in list(var.attrs.items()):
            if isinstance(value, bool):
                var.attrs[key] = int(value)
