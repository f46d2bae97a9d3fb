"""Figures of the paper from flowstruct's results (matplotlib; Figs. 4-7 and 9).

Every function draws on a given ``ax`` (or a new figure) and returns the
:class:`matplotlib.figure.Figure`; none calls ``plt.show()``, so they work with any
backend (Agg in the tests and on headless machines).

* :func:`plot_qr_pdf`: a Q-R joint PDF (:func:`flowstruct.qr_pdf`) as logarithmically
  spaced isolines with the ``Delta = 0`` curve (Figs. 4, 5);
* :func:`plot_pdf_grid`: a grid of such PDFs over two parameters, e.g. alpha and eps_A
  (Fig. 6), with common isoline levels so the panels compare;
* :func:`plot_variance`: a moment (e.g. ``qr_moments(...)["R_var"]``) against one
  parameter, one line per value of another (Fig. 7);
* :func:`plot_flow_classes`: particles coloured by :func:`flowstruct.classify_flow` class
  in a 2D frame or a slab of a 3D frame (Fig. 9);
* :func:`plot_structure_tracks`: the tracks of :func:`flowstruct.track_structures`, their
  centroids coloured by circulation (from :mod:`flowstruct.plot_structures`).
"""

from __future__ import annotations

import numpy as np

from .pdf import delta_zero_curve
from .plot_structures import plot_structure_tracks  # noqa: F401  (one door to the figures)

#: Colours of Fig. 9's classes by flag meaning (undefined: walls, zero tensors).
CLASS_COLOURS = {
    "undefined": "0.8",
    "neither": "tab:green",
    "rotation_dominated": "tab:red",
    "strain_dominated": "tab:blue",
}


def _figure_axes(ax, **subplot_kw):
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(**subplot_kw)
        return fig, ax
    return ax.figure, ax


def _log_levels(peak, levels):
    """``levels`` log-spaced isolines: an int gives one per half decade below ``peak``."""
    if np.ndim(levels) == 1:
        return np.asarray(levels, dtype=float)
    n = int(levels)
    # Half-decade steps below the peak (the paper's isolines are log spaced).
    return peak * 10.0 ** (-0.5 * np.arange(n)[::-1] - 0.25)


def plot_qr_pdf(pdf, ax=None, levels=7, delta_curve=True, cmap="viridis", colorbar=False):
    """Q-R joint PDF as logarithmically spaced isolines with the Delta = 0 curve (Figs. 4-5).

    Parameters
    ----------
    pdf : xarray.DataArray
        Dims ``("Q", "R")`` (one PDF from :func:`flowstruct.qr_pdf`; select a frame first
        if it has others).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure otherwise.
    levels : int or array_like, default 7
        Isoline values, or their number: log spaced by half decades below the PDF's peak
        (from ``0.56 peak`` down to ``1.8e-4 peak`` for 7).
    delta_curve : bool, default True
        Draw ``27 R^2 + 4 Q^3 = 0`` (:func:`flowstruct.delta_zero_curve`, ``P = 0``).
    cmap : str, default "viridis"
    colorbar : bool, default False

    Returns
    -------
    matplotlib.figure.Figure
        The figure of ``ax``; the isolines are a ContourSet in ``ax.collections``.
    """
    from matplotlib.colors import LogNorm

    if set(pdf.dims) != {"Q", "R"}:
        raise ValueError(f"pdf must have dims ('Q', 'R') only, got {pdf.dims}; select one")
    fig, ax = _figure_axes(ax)
    values = np.asarray(pdf.transpose("Q", "R").values, dtype=float)
    peak = np.nanmax(values) if np.isfinite(values).any() else 0.0
    if peak > 0:
        lv = _log_levels(peak, levels)
        # Zeros are empty bins: masked, so log isolines do not wrap around them.
        cs = ax.contour(pdf["R"].values, pdf["Q"].values,
                        np.ma.masked_less_equal(values, 0.0), levels=lv,
                        norm=LogNorm(vmin=lv[0], vmax=lv[-1]), cmap=cmap)
        if colorbar:
            fig.colorbar(cs, ax=ax, label="PDF")
    if delta_curve:
        r_lim = pdf.attrs.get("R_edges", pdf["R"].values)
        R, Q = delta_zero_curve(np.linspace(r_lim[0], r_lim[-1], 201))
        ax.plot(R, Q, "k--", lw=1, label=r"$\Delta = 0$")
    # The PDF's own extent (bin edges when known): the curve runs past it otherwise.
    q_edges = pdf.attrs.get("Q_edges", pdf["Q"].values)
    r_edges = pdf.attrs.get("R_edges", pdf["R"].values)
    ax.set_xlim(r_edges[0], r_edges[-1])
    ax.set_ylim(q_edges[0], q_edges[-1])
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.axvline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel("R")
    ax.set_ylabel("Q")
    return fig


def _label(da, dim):
    value = da.coords[dim].values if dim in da.coords else None
    return f"{dim} = {value:g}" if value is not None and np.ndim(value) == 0 else dim


def plot_pdf_grid(pdfs, row_dim, col_dim, levels=7, **kwargs):
    """A grid of Q-R PDFs over two parameters, e.g. alpha by eps_A (Fig. 6).

    Parameters
    ----------
    pdfs : xarray.DataArray
        Dims ``(row_dim, col_dim, "Q", "R")``, e.g. PDFs of several runs concatenated.
    row_dim, col_dim : str
        The parameters along the rows and the columns.
    levels : int or array_like, default 7
        As for :func:`plot_qr_pdf`, but an int is counted from the peak over all panels,
        so that the same isoline means the same density everywhere.
    **kwargs
        Passed to :func:`plot_qr_pdf`.

    Returns
    -------
    matplotlib.figure.Figure
        ``len(pdfs[row_dim]) * len(pdfs[col_dim])`` axes.
    """
    import matplotlib.pyplot as plt

    pdfs = pdfs.transpose(row_dim, col_dim, "Q", "R")
    nrow, ncol = pdfs.sizes[row_dim], pdfs.sizes[col_dim]
    fig, axes = plt.subplots(nrow, ncol, sharex=True, sharey=True, squeeze=False,
                             figsize=(3 * ncol, 3 * nrow))
    peak = float(pdfs.max())
    lv = _log_levels(peak, levels) if np.isfinite(peak) and peak > 0 else levels
    for i in range(nrow):
        for j in range(ncol):
            one = pdfs.isel({row_dim: i, col_dim: j})
            plot_qr_pdf(one, ax=axes[i, j], levels=lv, **kwargs)
            axes[i, j].set_title(f"{_label(one, row_dim)}, {_label(one, col_dim)}",
                                 fontsize="small")
            if i < nrow - 1:
                axes[i, j].set_xlabel("")
            if j > 0:
                axes[i, j].set_ylabel("")
    return fig



def plot_variance(var, x_dim, hue_dim=None, ax=None, marker="o"):
    """A moment against one parameter, one line per value of another (Fig. 7).

    Parameters
    ----------
    var : xarray.DataArray
        Dims ``(x_dim[, hue_dim])``, e.g. ``qr_moments(...)["R_var"]`` of runs over alpha
        and eps_A.
    x_dim : str
        The parameter on the x axis.
    hue_dim : str, optional
        One line per value of this dim.
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_axes(ax)
    x = var[x_dim].values if x_dim in var.coords else np.arange(var.sizes[x_dim])
    if hue_dim is None:
        ax.plot(x, var.transpose(x_dim).values, marker=marker)
    else:
        var = var.transpose(x_dim, hue_dim)
        hues = (var[hue_dim].values if hue_dim in var.coords
                else np.arange(var.sizes[hue_dim]))
        for k, h in enumerate(hues):
            ax.plot(x, var.isel({hue_dim: k}).values, marker=marker, label=f"{hue_dim} = {h}")
        ax.legend(fontsize="small")
    ax.set_xlabel(x_dim)
    ax.set_ylabel(var.attrs.get("long_name", var.name or ""))
    return fig


def plot_flow_classes(ds_frame, classes, axis="z", slab=None, ax=None, size=4.0):
    """Particles coloured by flow class in a 2D frame or a slab of a 3D one (Fig. 9).

    Parameters
    ----------
    ds_frame : xarray.Dataset
        One frame of a history (``position`` with dims ``(particle, space)``).
    classes : xarray.DataArray
        Dims ``(particle,)``: :func:`flowstruct.classify_flow` of the same frame (CF
        ``flag_values`` / ``flag_meanings`` give the legend).
    axis : str, default "z"
        3D only: the ``space`` label normal to the slab; the other two are plotted.
    slab : (float, float), optional
        3D only: the particles with ``lo <= position[axis] <= hi``; default the middle
        tenth of the particles' extent along ``axis``.
    ax : matplotlib.axes.Axes, optional
    size : float, default 4
        Marker size (points^2).

    Returns
    -------
    matplotlib.figure.Figure
    """
    pos = ds_frame["position"]
    if "time" in pos.dims:
        raise ValueError("ds_frame must be one frame: select a time first")
    labels = [str(s) for s in pos["space"].values]
    pos = np.asarray(pos.transpose("particle", "space").values)
    cls = np.asarray(classes.transpose("particle").values)
    if len(labels) == 3:
        k = labels.index(axis)
        if slab is None:
            lo, hi = np.nanmin(pos[:, k]), np.nanmax(pos[:, k])
            mid, half = 0.5 * (lo + hi), 0.05 * (hi - lo)
            slab = (mid - half, mid + half)
        keep = (pos[:, k] >= slab[0]) & (pos[:, k] <= slab[1])
        plane = [i for i in range(3) if i != k]
        pos, cls = pos[keep][:, plane], cls[keep]
        labels = [labels[i] for i in plane]
    fig, ax = _figure_axes(ax)
    values = np.asarray(classes.attrs.get("flag_values", np.unique(cls)))
    meanings = classes.attrs.get("flag_meanings", " ".join(str(v) for v in values)).split()
    for value, meaning in zip(values, meanings, strict=True):
        sel = cls == value
        if not sel.any():
            continue
        ax.scatter(pos[sel, 0], pos[sel, 1], s=size, lw=0,
                   color=CLASS_COLOURS.get(meaning), label=meaning.replace("_", " "))
    ax.set_aspect("equal")
    ax.set_xlabel(f"{labels[0]} (m)")
    ax.set_ylabel(f"{labels[1]} (m)")
    ax.legend(fontsize="small", markerscale=3)
    return fig
