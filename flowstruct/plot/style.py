r"""The package's figure style, shared by every figure function (``flowstruct.plot.eulerian``,
``flowstruct.plot.structures``, ``flowstruct.plot.lagrangian``).

- :func:`view_plane`: the two axes a 3D frame is drawn in, chosen from gravity (a dam break
  is seen from the side, x-z, not from above);
- :func:`decade_colorbar`: a colour bar of log-spaced isolines, numbered at every decade;
- :func:`fitted_limits`: axis limits fitted to where a binned density is non-zero, with a
  margin, so that nothing lies on the frame and no third of the axes stays empty;
- :func:`new_figure`: a figure in constrained layout, so that no label is clipped;
- :func:`unit_text` and :func:`symbol`: CF units (``s-1``) and the package's parameter names
  (``eps_A``) as the paper writes them (s\ :sup:`-1`, epsilon_A) on axes and in titles.
"""

from __future__ import annotations

import re

import numpy as np

#: How the parameters and measures of the package are written on a figure (mathtext).
SYMBOLS = {
    "eps_A": r"$\epsilon_A$", "alpha": r"$\alpha$", "beta": r"$\beta$", "time": "$t$",
    "spacing": "$\\Delta x$", "P": "$P$", "Q": "$Q$", "R": "$R$", "Delta": r"$\Delta$",
    "R_var": r"var($R$)", "Q_var": r"var($Q$)", "R_mean": r"mean($R$)", "Q_mean": r"mean($Q$)",
}


def view_plane(labels, gravity=None, extent=None):
    """The two ``space`` labels to draw a 3D frame in, and the one normal to them.

    Parameters
    ----------
    labels : sequence of str
        The ``space`` labels, e.g. ``("x", "y", "z")``.
    gravity : array_like, optional
        The gravity vector (the history's ``gravity`` attribute). The view then holds the
        vertical axis (gravity's largest component) and the horizontal axis of largest
        ``extent``: the side view of a dam break or a jet into a pool.
    extent : array_like, optional
        The extent of the particles of interest along each axis [m]; without gravity the
        axis of least extent is the normal (the thin direction of a slab-like flow).

    Returns
    -------
    (tuple of str, str)
        The two drawn labels in their order, and the normal's label.
    """
    labels = [str(s) for s in labels]
    extent = np.ones(len(labels)) if extent is None else np.asarray(extent, dtype=float)
    extent = np.where(np.isfinite(extent), extent, 0.0)
    g = None if gravity is None else np.abs(np.asarray(gravity, dtype=float).ravel())
    if g is not None and g.size == len(labels) and g.max() > 0:
        vertical = int(np.argmax(g))
        horizontal = [k for k in range(len(labels)) if k != vertical]
        across = max(horizontal, key=lambda k: extent[k])
        normal = next(k for k in horizontal if k != across)
        return (labels[across], labels[vertical]), labels[normal]
    normal = int(np.argmin(extent))
    drawn = [k for k in range(len(labels)) if k != normal]
    return (labels[drawn[0]], labels[drawn[1]]), labels[normal]


def decade_colorbar(fig, mappable, ax, levels, label):
    """A colour bar for log-spaced isolines, numbered ``10^k`` at each decade it spans.

    Isolines at half decades put tick marks between the decades, where matplotlib's log
    formatter writes nothing; this names the decades explicitly (at least two ticks: the
    end levels when the levels span less than a decade).
    """
    bar = fig.colorbar(mappable, ax=ax, label=label)
    logs = np.log10(np.asarray(levels, dtype=float))
    decades = np.arange(np.ceil(logs.min() - 1e-9), np.floor(logs.max() + 1e-9) + 1)
    ticks = 10.0 ** decades if decades.size >= 2 else np.asarray(levels)[[0, -1]]
    bar.set_ticks(ticks)
    bar.set_ticklabels([_power_of_ten(t) for t in ticks])
    bar.minorticks_off()
    return bar


def _power_of_ten(value):
    exponent = np.log10(value)
    if abs(exponent - round(exponent)) < 1e-9:
        return f"$10^{{{int(round(exponent))}}}$"
    mantissa, power = f"{value:.1e}".split("e")
    return f"${mantissa}\\times10^{{{int(power)}}}$"


def fitted_limits(values, edges, axis, margin=0.08):
    """Limits along ``axis`` of ``values`` (a 2D binned density with bin ``edges`` along
    that axis) around its non-zero bins, widened by ``margin`` of their span on each side
    (at least one bin), never narrower than one bin either side of the data."""
    edges = np.asarray(edges, dtype=float)
    filled = np.flatnonzero(np.nansum(np.where(values > 0, 1, 0), axis=1 - axis) > 0)
    if filled.size == 0:
        return float(edges[0]), float(edges[-1])
    lo, hi = edges[filled[0]], edges[filled[-1] + 1]
    pad = max(margin * (hi - lo), float(np.max(np.diff(edges))))
    return float(lo - pad), float(hi + pad)


def new_figure(nrows=1, ncols=1, **subplot_kw):
    """``plt.subplots`` in constrained layout (labels, colour bars and titles never clipped);
    returns the figure and a 2D array of axes (``squeeze=False``)."""
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, squeeze=False, layout="constrained", **subplot_kw)


def unit_text(units):
    """CF/UDUNITS units (``"m2 s-1"``) as figure text (``"m$^{2}$ s$^{-1}$"``); ``""`` for
    dimensionless (``"1"``, ``""`` or None)."""
    if units in (None, "", "1"):
        return ""
    return re.sub(r"(?<=[A-Za-z])(-?\d+)", r"$^{\1}$", str(units))


def symbol(name):
    """The figure symbol of a parameter or measure (:data:`SYMBOLS`), else ``name`` itself."""
    return SYMBOLS.get(str(name), str(name))


def axis_label(name, units=None, note=""):
    """``"<symbol> [<units>]"``, with an optional note in parentheses (e.g. the equation)."""
    text = symbol(name) + (f" ({note})" if note else "")
    units = unit_text(units)
    return f"{text} [{units}]" if units else text


def value_label(name, value):
    """``"<symbol> = <value>"`` for a panel title or a legend entry."""
    return f"{symbol(name)} = {value:g}" if np.ndim(value) == 0 and \
        np.issubdtype(np.asarray(value).dtype, np.number) else f"{symbol(name)} = {value}"
