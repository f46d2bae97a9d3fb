"""The whole Eulerian chain on one history, as the ``flowstruct analyse`` command runs it.

    open_history -> velocity_gradient -> smooth_vgt -> normalise_vgt -> invariants
                 -> classify_flow -> qr_pdf (3D) -> figures

Everything is computed frame by frame on the dask-backed history, so a history larger than
memory is fine; the outputs are small.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from .batch import write_netcdf
from .checks import (
    check_analysis,
    contained,
    no_usable_data,
    refuse_overwrite,
    safe_name,
    save_figure,
)
from .classify import classify_flow
from .invariants import invariants
from .io import open_history
from .pdf import qr_moments, qr_pdf
from .vgt import normalise_vgt, smooth_vgt, velocity_gradient


def analyse_history(path, out_dir, *, eps_A=0.5, method="corrected", frame=-1,
                    figures=True, overwrite=True):
    """Classify a history's flow and write its invariants, classes, Q-R PDF and figures.

    Parameters
    ----------
    path : path
        A particle history (``data_schema.md``).
    out_dir : path
        Where the outputs go (created if needed).
    eps_A : float
        The smoothing coefficient of eq. 28 (one pass).
    method : {"corrected", "sph"}
        The VGT estimate (:func:`flowstruct.velocity_gradient`).
    frame : int
        The frame shown in the class figure (default: the last).
    figures : bool
        Also write PNG figures (matplotlib, Agg backend).
    overwrite : bool
        Replace outputs that exist (``flowstruct analyse`` passes ``--overwrite``,
        default off there); without it an existing one is refused before any work
        (OutputExistsError). Never over the history (a ValueError).

    Returns
    -------
    dict
        Output name -> path: ``classes`` (netCDF: P, Q[, R], Delta and ``flow_class`` per
        frame and particle), and for 3D histories ``qr_pdf`` (netCDF: the Q-R PDF over
        all frames, with its moments), plus ``qr_pdf_png`` and ``flow_classes_png``.
        Each is written atomically (a temporary file renamed when complete); the folder
        is created if missing.
    """
    check_analysis([eps_A], 1, method)
    out_dir = Path(out_dir)
    stem = safe_name(Path(path).stem, default="history")
    names = {"classes": f"{stem}_classes.nc", "qr_pdf": f"{stem}_qr_pdf.nc",
             "qr_pdf_png": f"{stem}_qr_pdf.png", "flow_classes_png": f"{stem}_flow_classes.png"}
    refuse_overwrite([out_dir / n for n in names.values()], [path])  # before it is opened
    ds = open_history(path, chunks={"time": 1})
    try:
        frame = _frame_index(frame, ds.sizes["time"])
        wanted = _written(names, int(ds.attrs["dimension"]), figures)
        refuse_overwrite([out_dir / names[k] for k in wanted], [path], overwrite=overwrite)
        out_dir.mkdir(parents=True, exist_ok=True)
        paths = {key: contained(out_dir, n) for key, n in names.items()}
        return _outputs(ds, path, paths, (eps_A, method, frame, figures, overwrite))
    finally:
        ds.close()


def _written(names, dimension, figures):
    """The outputs that will be written: the Q-R PDF only in 3D, figures if asked for."""
    return [k for k in names if (dimension == 3 or "qr_pdf" not in k)
            and (figures or not k.endswith("_png"))]


def _frame_index(frame, n_time):
    if not -n_time <= int(frame) < n_time:
        raise ValueError(f"frame {frame} out of range: the history has {n_time} frames")
    return int(frame)


def _has_samples(source):
    """The verify step of the classes file: at least one finite Q (a usable VGT)."""
    def verify(tmp):
        with xr.open_dataset(tmp, chunks={"time": 1}) as written:
            if not bool(np.isfinite(written["Q"]).any()):
                raise no_usable_data(source)
    return verify


def _outputs(ds, path, paths, options):
    """Compute and write the outputs of :func:`analyse_history` (each atomically);
    ``options``: (eps_A, method, frame, figures, overwrite)."""
    eps_A, method, frame, figures, overwrite = options
    stem = Path(path).stem
    A = velocity_gradient(ds, method=method)
    A = normalise_vgt(smooth_vgt(A, ds, eps_A))
    inv = invariants(A)
    classes = classify_flow(inv)
    result = inv.assign(flow_class=classes)
    result.attrs = {"source_history": str(path), "eps_A": eps_A, "vgt_method": method,
                    "Conventions": "CF-1.11"}
    # Coordinates that are flags of the tensor are not needed beside the classes.
    result = result.drop_vars([c for c in ("vgt_valid", "vgt_normalised") if c in result.coords])
    outputs = {"classes": paths["classes"]}
    write_netcdf(result, outputs["classes"], verify=_has_samples(path), overwrite=overwrite)

    dimension = int(ds.attrs["dimension"])
    pdf = None
    if dimension == 3:
        pdf = qr_pdf(inv, dims=("time", "particle")).compute()
        moments = qr_moments(inv, dims=("time", "particle")).compute()
        pdf_ds = xr.merge([pdf.to_dataset(), moments])
        pdf_ds.attrs = {k: v for k, v in pdf.attrs.items() if not isinstance(v, np.ndarray)}
        pdf_ds["Q_edges"] = ("Q_edge", np.asarray(pdf.attrs["Q_edges"]))
        pdf_ds["R_edges"] = ("R_edge", np.asarray(pdf.attrs["R_edges"]))
        outputs["qr_pdf"] = paths["qr_pdf"]
        write_netcdf(pdf_ds, outputs["qr_pdf"], overwrite=overwrite)

    if figures:
        import matplotlib

        matplotlib.use("Agg")
        from . import plot

        if pdf is not None:
            fig = plot.plot_qr_pdf(pdf, colorbar=True)
            fig.axes[0].set_title(f"{stem}: Q-R PDF of the normalised VGT, all frames "
                                  f"(eps_A = {eps_A:g})")
            outputs["qr_pdf_png"] = paths["qr_pdf_png"]
            save_figure(fig, outputs["qr_pdf_png"], overwrite=overwrite, dpi=120,
                        bbox_inches="tight")
        frame_ds = ds.isel(time=frame).load()
        frame_classes = classes.isel(time=frame).load()
        fig = plot.plot_flow_classes(frame_ds, frame_classes,
                                     axis="y" if dimension == 3 else "z")
        fig.axes[0].set_title(f"{stem}: flow classes at t = {float(frame_ds.time):.3g} s")
        outputs["flow_classes_png"] = paths["flow_classes_png"]
        save_figure(fig, outputs["flow_classes_png"], overwrite=overwrite, dpi=120,
                    bbox_inches="tight")
    return outputs
