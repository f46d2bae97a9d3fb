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
  in a 2D frame or a slab of a 3D frame (Fig. 9).
"""

from __future__ import annotations

import numpy as np

from solver.core import schema

from ..eulerian.pdf import delta_zero_curve
from .style import (axis_label, decade_colorbar, fitted_limits, new_figure, symbol,
                    value_label, view_plane)

#: Colours of Fig. 9's classes by flag meaning (undefined: fluid without a valid tensor).
CLASS_COLOURS = {
    "undefined": "0.8",
    "neither": "tab:green",
    "rotation_dominated": "tab:red",
    "strain_dominated": "tab:blue",
}


def _figure_axes(ax, **subplot_kw):
    """``ax`` and its figure, or one new axes in constrained layout."""
    if ax is None:
        fig, axes = new_figure(1, 1, **subplot_kw)
        return fig, axes[0, 0]
    return ax.figure, ax


def _log_levels(peak, levels):
    """``levels`` log-spaced isolines: an int gives one per half decade, from the highest
    half decade at or below ``peak`` down (so that every other isoline is a decade, and
    the colour bar can number them)."""
    if np.ndim(levels) == 1:
        return np.asarray(levels, dtype=float)
    n = int(levels)
    top = np.floor(2.0 * np.log10(peak) + 1e-9) / 2.0
    return 10.0 ** (top - 0.5 * np.arange(n)[::-1])


def plot_qr_pdf(pdf, ax=None, levels=7, delta_curve=True, cmap="viridis", colorbar=False,
                fit_range=True):
    """Q-R joint PDF as logarithmically spaced isolines with the Delta = 0 curve (Figs. 4-5).

    Parameters
    ----------
    pdf : xarray.DataArray
        Dims ``("Q", "R")`` (one PDF from :func:`flowstruct.qr_pdf`; select a frame first
        if it has others).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure otherwise.
    levels : int or array_like, default 7
        Isoline values, or their number: log spaced by half decades, from the highest half
        decade at or below the PDF's peak down (three decades for 7).
    delta_curve : bool, default True
        Draw ``27 R^2 + 4 Q^3 = 0`` (:func:`flowstruct.delta_zero_curve`, ``P = 0``), with a
        legend entry.
    cmap : str, default "viridis"
    colorbar : bool, default False
        A colour bar numbered at each decade (:func:`flowstruct.plot.style.decade_colorbar`).
    fit_range : bool, default True
        Axis limits around the bins at or above the lowest isoline, with a margin
        (:func:`flowstruct.plot.style.fitted_limits`), so that an isoline at the PDF's edge
        (the pile-up of pure strain at the normalised bound Q = -1/2) is not drawn on the
        frame; False: the PDF's own range.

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
    q_edges = np.asarray(pdf.attrs.get("Q_edges", pdf["Q"].values), dtype=float)
    r_edges = np.asarray(pdf.attrs.get("R_edges", pdf["R"].values), dtype=float)
    peak = np.nanmax(values) if np.isfinite(values).any() else 0.0
    if peak > 0:
        lv = _log_levels(peak, levels)
        # Zeros are empty bins: masked, so log isolines do not wrap around them.
        cs = ax.contour(pdf["R"].values, pdf["Q"].values,
                        np.ma.masked_less_equal(values, 0.0), levels=lv,
                        norm=LogNorm(vmin=lv[0], vmax=lv[-1]), cmap=cmap)
        if colorbar:
            decade_colorbar(fig, cs, ax, lv, "joint PDF of (R, Q)")
    limits = ((r_edges[0], r_edges[-1]), (q_edges[0], q_edges[-1]))
    if fit_range and peak > 0 and q_edges.size == values.shape[0] + 1:
        drawn = np.where(values >= lv[0], values, 0.0)  # the bins the isolines enclose
        limits = (fitted_limits(drawn, r_edges, 1), fitted_limits(drawn, q_edges, 0))
    if delta_curve:
        R, Q = delta_zero_curve(np.linspace(*limits[0], 401))
        ax.plot(R, Q, "k--", lw=1, label=r"$\Delta = 0$")
        ax.legend(loc="upper right", fontsize="small")
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.axvline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel(f"R {_units(pdf, 'R')}")
    ax.set_ylabel(f"Q {_units(pdf, 'Q')}")
    return fig


def _units(pdf, name):
    """The axis label's units: ``(normalised, eq. 29)`` for the dimensionless invariants."""
    units = pdf[name].attrs.get("units", "1")
    return "(normalised, eq. 29)" if units == "1" else f"[{units}]"


def _label(da, dim):
    value = da.coords[dim].values if dim in da.coords else None
    return value_label(dim, value) if value is not None and np.ndim(value) == 0 else symbol(dim)


def plot_pdf_grid(pdfs, row_dim, col_dim, levels=7, colorbar=True, **kwargs):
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
    colorbar : bool, default True
        One colour bar for the whole grid, numbered at each decade (the levels are common).
    **kwargs
        Passed to :func:`plot_qr_pdf`.

    Returns
    -------
    matplotlib.figure.Figure
        ``len(pdfs[row_dim]) * len(pdfs[col_dim])`` panel axes (then the colour bar's),
        each titled with its two parameter values; the Delta = 0 curve's legend once, in
        the first panel.
    """
    pdfs = pdfs.transpose(row_dim, col_dim, "Q", "R")
    nrow, ncol = pdfs.sizes[row_dim], pdfs.sizes[col_dim]
    fig, axes = new_figure(nrow, ncol, sharex=True, sharey=True,
                           figsize=(2.8 * ncol + 1.0, 2.7 * nrow + 0.4))
    peak = float(pdfs.max())
    lv = _log_levels(peak, levels) if np.isfinite(peak) and peak > 0 else levels
    for i in range(nrow):
        for j in range(ncol):
            one = pdfs.isel({row_dim: i, col_dim: j})
            ax = axes[i, j]
            plot_qr_pdf(one, ax=ax, levels=lv, **kwargs)
            ax.set_title(f"{_label(one, row_dim)}, {_label(one, col_dim)}", fontsize="small")
            if ax.get_legend() is not None and (i, j) != (0, 0):
                ax.get_legend().remove()
            ax.label_outer()
    contours = [c for c in axes[0, 0].collections if hasattr(c, "levels")]
    if colorbar and contours and np.ndim(lv) == 1:
        decade_colorbar(fig, contours[0], axes, lv, "joint PDF of (R, Q)")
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
        The x axis named by the parameter's symbol and units, the y axis by the moment's
        symbol (e.g. var(R)) and units, the legend titled by ``hue_dim``.
    """
    fig, ax = _figure_axes(ax, figsize=(5.5, 4.0))
    x = var[x_dim].values if x_dim in var.coords else np.arange(var.sizes[x_dim])
    if hue_dim is None:
        ax.plot(x, var.transpose(x_dim).values, marker=marker)
    else:
        var = var.transpose(x_dim, hue_dim)
        hues = (var[hue_dim].values if hue_dim in var.coords
                else np.arange(var.sizes[hue_dim]))
        for k, h in enumerate(hues):
            ax.plot(x, var.isel({hue_dim: k}).values, marker=marker,
                    label=value_label(hue_dim, h))
        ax.legend(fontsize="small", title=symbol(hue_dim))
    x_units = var[x_dim].attrs.get("units") if x_dim in var.coords else None
    ax.set_xlabel(axis_label(x_dim, x_units))
    name = str(var.name or "")
    ax.set_ylabel(axis_label(name, var.attrs.get("units")) if name in _MOMENT_NAMES
                  else var.attrs.get("long_name", name))
    return fig


#: Moments whose symbol (flowstruct.plot.style.SYMBOLS) names the y axis of plot_variance.
_MOMENT_NAMES = ("R_var", "Q_var", "R_mean", "Q_mean")


def plot_flow_classes(ds_frame, classes, axis=None, slab=None, ax=None, size=4.0):
    """Fluid particles coloured by flow class in a 2D frame or a slab of a 3D one (Fig. 9).

    Only fluid particles carry a class; walls and other non-fluid particles (by the
    frame's ``kind``) are drawn as a thin grey outline, not as "undefined". A fluid
    particle without a valid tensor is "no valid VGT".

    Parameters
    ----------
    ds_frame : xarray.Dataset
        One frame of a history (``position`` with dims ``(particle, space)``; ``kind`` and
        the ``gravity`` attribute when it has them).
    classes : xarray.DataArray
        Dims ``(particle,)``: :func:`flowstruct.classify_flow` of the same frame (CF
        ``flag_values`` / ``flag_meanings`` give the legend).
    axis : str, optional
        3D only: the ``space`` label normal to the slab; the other two are plotted. Default
        from gravity (:func:`flowstruct.plot.style.view_plane`): the side view, e.g. the
        x-z plane of a dam break.
    slab : (float, float), optional
        3D only: the particles with ``lo <= position[axis] <= hi``; default the middle
        tenth of the fluid's extent along ``axis``, at least 1.5 particle spacings thick.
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
    pos = np.asarray(pos.transpose("particle", "space").values, dtype=float)
    cls = np.asarray(classes.transpose("particle").values)
    fluid = _fluid_rows(ds_frame, pos.shape[0])
    if len(labels) == 3:
        pos, cls, fluid, labels = _slab(ds_frame, (pos, cls, fluid, labels), axis, slab)
    fig, ax = _figure_axes(ax)
    walls = ~fluid & np.isfinite(pos).all(axis=1)
    if walls.any():
        ax.scatter(pos[walls, 0], pos[walls, 1], s=0.3 * size, lw=0, color="0.75",
                   label="walls (no class)", zorder=1)
    values = np.asarray(classes.attrs.get("flag_values", np.unique(cls)))
    meanings = classes.attrs.get("flag_meanings", " ".join(str(v) for v in values)).split()
    for value, meaning in zip(values, meanings, strict=True):
        sel = fluid & (cls == value)
        if sel.any():
            ax.scatter(pos[sel, 0], pos[sel, 1], s=size, lw=0, zorder=2,
                       color=CLASS_COLOURS.get(meaning), label=_class_words(meaning))
    ax.set_aspect("equal")
    ax.set_xlabel(axis_label(labels[0], "m"))
    ax.set_ylabel(axis_label(labels[1], "m"))
    ax.legend(fontsize="small", markerscale=3, loc="upper right")
    return fig


def _class_words(meaning):
    return "no valid VGT" if meaning == "undefined" else meaning.replace("_", " ")


def _fluid_rows(ds_frame, n):
    """Which particles are fluid: by ``kind`` when the frame has it, else all."""
    if "kind" not in ds_frame:
        return np.ones(n, dtype=bool)
    return np.asarray(ds_frame["kind"].values) == schema.KIND_FLUID


def _slab(ds_frame, drawn, axis, slab):
    """The particles of a 3D frame in the slab normal to ``axis`` (default from gravity),
    and the two in-plane labels: ``(pos, cls, fluid, labels)`` restricted and projected."""
    pos, cls, fluid, labels = drawn
    body = pos[fluid] if fluid.any() else pos
    extent = np.nanmax(body, axis=0) - np.nanmin(body, axis=0)
    if axis is None:
        plane, axis = view_plane(labels, ds_frame.attrs.get("gravity"), extent)
    else:
        plane = tuple(s for s in labels if s != axis)
    k = labels.index(axis)
    if slab is None:
        lo, hi = np.nanmin(body[:, k]), np.nanmax(body[:, k])
        # A tenth of the extent, but never thinner than a particle layer (not empty).
        spacing = ds_frame.attrs.get("spacing", (np.prod(np.maximum(extent, 1e-300))
                                                 / max(len(body), 1)) ** (1 / 3))
        mid, half = 0.5 * (lo + hi), max(0.05 * (hi - lo), 0.75 * float(spacing))
        slab = (mid - half, mid + half)
    keep = (pos[:, k] >= slab[0]) & (pos[:, k] <= slab[1])
    cols = [labels.index(p) for p in plane]
    return pos[keep][:, cols], cls[keep], fluid[keep], list(plane)
