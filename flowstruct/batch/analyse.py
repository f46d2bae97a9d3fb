"""The whole Eulerian chain on one history, as the ``flowstruct analyse`` command runs it.

    open_history -> for each frame, once: velocity_gradient -> smooth_vgt -> normalise_vgt
                 -> invariants -> classify_flow -> classes file, Q-R counts and moments
                 -> qr_pdf (3D) -> figures

One pass over the frames (:mod:`flowstruct.batch.analyse_pass`): each frame's VGT is computed
once and feeds the classes file, the Q-R PDF and its moments, so a history larger than
memory is fine (one frame at a time); the outputs are small (``data_schema.md``, "Classes
and PDF files").
"""

from __future__ import annotations

from pathlib import Path

from solver.core.output_guard import atomic_output

from .analyse_pass import Chain, one_pass
from .reduce import write_netcdf
from ..io.checks import (check_analysis, check_bins, contained, refuse_overwrite, safe_name,
                         save_figure)
from ..io import open_history
from ..eulerian.pdf import is_auto


def analyse_history(path, out_dir, *, eps_A=0.5, method="corrected", frame=-1,
                    figures=True, overwrite=True, progress=False, bins="auto"):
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
    progress : bool, default False
        A progress bar over the frames on stderr (:func:`solver.core.progress.progress_bar`:
        tqdm on a terminal, a plain line every 10% or 30 s in a log); ``flowstruct
        analyse`` shows it unless ``--no-progress``.
    bins : "auto", int or (int, int), default "auto"
        The Q-R histogram's bins over the default ranges (:func:`flowstruct.qr_pdf`);
        "auto" follows the sample count (:func:`flowstruct.eulerian.pdf.auto_bins`).

    Returns
    -------
    dict
        Output name -> path: ``classes`` (netCDF: P, Q[, R], Delta and ``flow_class`` per
        frame and fluid particle: :mod:`flowstruct.io.classes_file`), and for 3D histories
        ``qr_pdf`` (netCDF: the Q-R PDF over all frames, its counts and its moments), plus
        ``qr_pdf_png`` and ``flow_classes_png``.
        Each is written atomically (a temporary file renamed when complete); the folder
        is created if missing.
    """
    check_analysis([eps_A], 1, method)
    if not is_auto(bins):
        check_bins(bins)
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
        return _outputs(ds, path, paths,
                        (eps_A, method, frame, figures, overwrite, progress, bins))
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


def _outputs(ds, path, paths, options):
    """Compute and write the outputs of :func:`analyse_history` (each atomically) in one
    pass over the frames (:func:`flowstruct.batch.analyse_pass.one_pass`); ``options``: (eps_A,
    method, frame, figures, overwrite, progress, bins)."""
    eps_A, method, frame, figures, overwrite, progress, bins = options
    stem = Path(path).stem
    attrs = {"source_history": str(path), "eps_A": eps_A, "vgt_method": method,
             "Conventions": "CF-1.11"}
    pass_options = {"source": path, "shown": frame % ds.sizes["time"], "progress": progress,
                    "attrs": {"title": f"flow classes of {stem} (flowstruct analyse)",
                              **attrs}}
    outputs = {"classes": paths["classes"]}
    # The classes file is written as the frames go by; renamed into place when complete.
    with atomic_output(outputs["classes"], overwrite=overwrite) as tmp:
        result = one_pass(ds, Chain(eps_A, method, bins), tmp, pass_options)
    if result.pdf_dataset is not None:
        pdf_ds = result.pdf_dataset
        rule = {k: v for k, v in result.pdf.attrs.items() if k == "bins_rule"}
        pdf_ds.attrs = {"title": f"Q-R joint PDF of {stem} (flowstruct analyse)", **attrs,
                        "reduced_dims": "time particle", **rule}
        outputs["qr_pdf"] = paths["qr_pdf"]
        write_netcdf(pdf_ds, outputs["qr_pdf"], overwrite=overwrite)
    if figures:
        outputs.update(_figures(ds, result, paths, (stem, eps_A, method, frame, overwrite)))
    return outputs


def _figures(ds, result, paths, options):
    """The Q-R PDF figure (3D) and the class figure of the chosen frame; ``options``:
    (stem, eps_A, method, frame, overwrite). Each title says what was plotted: the run, the
    time (window), the VGT method and eps_A. Returns their names and paths."""
    import matplotlib

    matplotlib.use("Agg")
    from ..plot import eulerian as plot
    from ..plot.style import value_label

    stem, eps_A, method, frame, overwrite = options
    how = f"{method} VGT, {value_label('eps_A', eps_A)}"
    times = ds["time"].values
    written = {}
    if result.pdf is not None:
        fig = plot.plot_qr_pdf(result.pdf, colorbar=True)
        fig.axes[0].set_title(f"{stem}: Q-R PDF over t = {times[0]:.3g}-{times[-1]:.3g} s "
                              f"({times.size} frames)\n{how}", fontsize="medium")
        written["qr_pdf_png"] = save_figure(fig, paths["qr_pdf_png"], overwrite=overwrite,
                                            dpi=120, bbox_inches="tight")
    frame_ds = ds.isel(time=frame).load()
    fig = plot.plot_flow_classes(frame_ds, result.shown_classes)  # 3D: the side view
    fig.axes[0].set_title(f"{stem}: flow classes at t = {float(frame_ds.time):.3g} s "
                          f"({how})", fontsize="medium")
    written["flow_classes_png"] = save_figure(fig, paths["flow_classes_png"],
                                              overwrite=overwrite, dpi=120,
                                              bbox_inches="tight")
    return written
