"""Figures of the seed paper's Lagrangian section (Figs. 10-15) and of FTLE fields.

Every function draws on given axes (or a new figure) and returns the
:class:`matplotlib.figure.Figure`; none calls ``plt.show()``.

* :func:`plot_trajectories`: particle paths of one or more groups, side by side or
  overlaid (Figs. 10, 13: SPH particles blue, tracers red);
* :func:`plot_dispersion`: relative dispersion (eq. 30) and, beside it, the couples' mean
  FTLE (eq. 31) against the time since pairing (Figs. 11, 15: SPH black, tracers blue,
  mixed red);
* :func:`plot_ftle_field`: an FTLE field on its particles (scatter) or on a seeding grid;
* :func:`plot_group_invariants`: the group-averaged invariants with their spread
  (Figs. 12, 14).
"""

from __future__ import annotations

import numpy as np

from solver.core import schema

from .style import axis_label, new_figure, unit_text

#: The paper's colours: trajectories (Figs. 10, 13) and couples (Figs. 11, 15).
GROUP_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple")
COUPLE_COLOURS = ("black", "tab:blue", "tab:red", "tab:green")


def _figure(ax, ncols=1, **kw):
    """New axes in constrained layout (:func:`~flowstruct.plot.style.new_figure`), or the
    ``ncols`` axes given."""
    if ax is None:
        fig, axes = new_figure(1, ncols, **kw)
        return fig, list(axes[0])
    axes = list(np.atleast_1d(ax))
    if len(axes) != ncols:
        raise ValueError(f"need {ncols} axes, got {len(axes)}")
    return axes[0].figure, axes


def _as_dict(obj, default_label):
    if isinstance(obj, dict):
        return obj
    return {default_label: obj}


def plot_trajectories(ds, groups, *, plane=("x", "y"), side_by_side=True, ax=None,
                      colours=GROUP_COLOURS, linewidth=0.7, alpha=0.8, mark_start=True):
    """Paths of particle groups (Figs. 10 and 13).

    Parameters
    ----------
    ds : xarray.Dataset
        A particle history.
    groups : dict of label -> particle ids, or ids
        E.g. ``{"SPH": pairs.first.values, "tracers": pairs.second.values}``.
    plane : pair of str, default ("x", "y")
        The two components drawn (a 3D history is projected on them).
    side_by_side : bool, default True
        One panel per group (the paper's layout); False overlays them on one.
    ax : Axes or sequence of Axes, optional
    mark_start : bool, default True
        A dot where each path starts (its first finite position), with a legend entry.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per group (or one), titled with the group and its particle count, the
        time span in the legend; equal scales on both axes, in metres.
    """
    groups = _as_dict(groups, "particles")
    paths = {label: _paths(ds, ids, plane) for label, ids in groups.items()}
    n_panels = len(groups) if side_by_side else 1
    fig, axes = _figure(ax, n_panels, figsize=_trajectory_size(paths, n_panels),
                        sharex=True, sharey=True) if ax is None else _figure(ax, n_panels)
    times = ds["time"].values
    span = f"t = {times[0]:g}-{times[-1]:g} s" if times.size else ""
    for g, (label, (u, v)) in enumerate(paths.items()):
        a = axes[g if side_by_side else 0]
        colour = colours[g % len(colours)]
        for p in range(u.shape[1]):
            a.plot(u[:, p], v[:, p], color=colour, lw=linewidth, alpha=alpha,
                   label=f"{label}, {span}" if p == 0 else None)
        if mark_start and u.shape[1]:
            first = np.argmax(np.isfinite(u), axis=0)
            cols = np.arange(u.shape[1])
            a.plot(u[first, cols], v[first, cols], "o", color=colour, ms=2.5,
                   label=f"{label}: start")
        a.set_xlabel(axis_label(plane[0], "m"))
        a.set_ylabel(axis_label(plane[1], "m"))
        a.set_aspect("equal", adjustable="box")
        if side_by_side:
            a.set_title(f"{label} ({u.shape[1]} particles)")
    for a in axes:  # below the panel: paths fill the axes, and a legend inside hides some
        if a.lines:
            a.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14),
                     ncols=2, frameon=False)
    return fig


def _paths(ds, ids, plane):
    """The (time, particle) arrays of the two drawn components of ``ids``' positions."""
    pos = ds["position"].sel({schema.PARTICLE_DIM: np.asarray(ids)})
    return tuple(np.asarray(pos.sel({schema.SPACE_DIM: c}).values, dtype=float)
                 for c in plane)


def _trajectory_size(paths, n_panels, height=4.0):
    """A figure size whose panels follow the paths' aspect (no wide empty margins)."""
    u = np.concatenate([p[0].ravel() for p in paths.values()])
    v = np.concatenate([p[1].ravel() for p in paths.values()])
    du, dv = np.nanmax(u) - np.nanmin(u), np.nanmax(v) - np.nanmin(v)
    aspect = np.clip(du / dv, 0.5, 3.0) if np.isfinite(du / dv) and dv > 0 else 1.0
    return (min(0.6 + height * aspect * n_panels, 16.0), height)


def _mean_over_pairs(da):
    if "pair" in da.dims:
        return da.mean("pair", skipna=True)
    return da


def plot_dispersion(dispersion, ftle=None, *, ax=None, colours=COUPLE_COLOURS, log=True):
    """Relative dispersion (eq. 30) and the couples' FTLE (eq. 31) against the time since
    pairing (Figs. 11 and 15).

    Parameters
    ----------
    dispersion : dict of label -> DataArray, or DataArray
        :func:`flowstruct.lagrangian.pairs.relative_dispersion` results (dim ``time``, coordinate
        ``elapsed``), e.g. ``{"SPH": d_sph, "passive": d_tr, "mixed": d_mix}``.
    ftle : dict of label -> DataArray, optional
        :func:`flowstruct.lagrangian.pairs.pair_ftle` results (averaged over ``pair`` here), drawn
        in a second panel.
    log : bool, default True
        Logarithmic dispersion axis (the couple kinds differ by orders of magnitude). The
        zero dispersion of mixed couples at pairing has no place on it and is left out.
    """
    dispersion = _as_dict(dispersion, "couples")
    ftle = None if ftle is None else _as_dict(ftle, "couples")
    n_panels = 1 if ftle is None else 2
    fig, axes = _figure(ax, n_panels, figsize=(5 * n_panels, 3.8)) if ax is None \
        else _figure(ax, n_panels)
    for c, (label, da) in enumerate(dispersion.items()):
        values = np.asarray(da.values, dtype=float)
        if log:
            values = np.where(values > 0, values, np.nan)
        axes[0].plot(_elapsed(da), values, color=colours[c % len(colours)], label=label)
    units = dispersion[next(iter(dispersion))].attrs.get("units", "m")
    axes[0].set_xlabel("time since pairing [s]")
    axes[0].set_ylabel(f"$D$ [{unit_text(units)}]")
    if log:
        axes[0].set_yscale("log")
    axes[0].legend(title="couples", fontsize="small")
    axes[0].set_title("relative dispersion (eq. 30)")
    if ftle is not None:
        for c, (label, da) in enumerate(ftle.items()):
            axes[1].plot(_elapsed(da), _mean_over_pairs(da).values,
                         color=colours[c % len(colours)], label=label)
        axes[1].axhline(0.0, color="0.6", lw=0.5)
        axes[1].set_xlabel("time since pairing [s]")
        axes[1].set_ylabel(r"$\Lambda$ [s$^{-1}$]")
        axes[1].legend(title="couples", fontsize="small")
        axes[1].set_title("pair FTLE (eq. 31), mean over couples")
    return fig


def _elapsed(da):
    return da["elapsed"].values if "elapsed" in da.coords else da["time"].values


def plot_ftle_field(ftle, positions=None, *, ds=None, shape=None, plane=("x", "y"), ax=None,
                    cmap="viridis", colorbar=True, size=None, vmin=None, vmax=None):
    """An FTLE field: on a seeding grid (``shape``) as an image, else a scatter of particles.

    Parameters
    ----------
    ftle : xarray.DataArray or array_like, shape (n,)
        From :func:`flowstruct.lagrangian.ftle.ftle_field` or :func:`ftle_from_flow_map`.
    positions : array_like, shape (n, d), optional
        Where the values live (the start positions). Default: from ``ds`` at the
        field's ``t0`` (attribute) for a :func:`ftle_field` result.
    ds : xarray.Dataset, optional
        The history the field came from.
    shape : (ny, nx), optional
        The seeds form this grid (index ``[j, i]``, x fastest, as from ``np.meshgrid``):
        drawn with ``pcolormesh``.
    size : float, optional
        Marker area of the scatter [points^2]; default: from the particles' mean spacing in
        the drawn plane, so that the markers tile the flow.
    """
    values = np.asarray(getattr(ftle, "values", ftle), dtype=np.float64)
    u, v = _ftle_positions(ftle, positions, ds, plane)
    fig, axes = _figure(ax, 1, figsize=(7, 3.8)) if ax is None else _figure(ax, 1)
    a = axes[0]
    if shape is not None:
        ny, nx = shape
        artist = a.pcolormesh(u.reshape(ny, nx), v.reshape(ny, nx), values.reshape(ny, nx),
                              cmap=cmap, shading="nearest", vmin=vmin, vmax=vmax)
    else:
        keep = np.isfinite(values)
        size = _marker_area(a, u[keep], v[keep]) if size is None else size
        artist = a.scatter(u[keep], v[keep], c=values[keep], s=size, cmap=cmap, vmin=vmin,
                           vmax=vmax, linewidths=0)
    a.set_aspect("equal")
    a.set_xlabel(axis_label(plane[0], "m"))
    a.set_ylabel(axis_label(plane[1], "m"))
    attrs = getattr(ftle, "attrs", {})
    if "T" in attrs:
        start = f" from t0 = {float(attrs['t0']):g} s" if "t0" in attrs else ""
        a.set_title(f"{attrs.get('direction', '')} FTLE{start}, T = {attrs['T']:g} s".strip())
    if colorbar:
        fig.colorbar(artist, ax=a, label=r"FTLE [s$^{-1}$]")
    return fig


def _ftle_positions(ftle, positions, ds, plane):
    """The two drawn coordinates of the field's points (given, or its history's at t0)."""
    if positions is None:
        if ds is None:
            raise ValueError("plot_ftle_field: give positions, or ds for a ftle_field result")
        k = int(np.argmin(np.abs(ds["time"].values - float(ftle.attrs["t0"]))))
        frame = ds["position"].isel(time=k).sel({schema.PARTICLE_DIM: ftle["particle"].values})
        return tuple(np.asarray(frame.sel({schema.SPACE_DIM: c}).values) for c in plane)
    positions = np.asarray(positions, dtype=np.float64)
    labels = schema.COMPONENTS[: positions.shape[1]]
    return tuple(positions[:, labels.index(c)] for c in plane)


def _marker_area(ax, u, v):
    """A marker area [points^2] about one mean particle spacing across, in ``ax``'s scale."""
    if u.size < 2:
        return 20.0
    extent = max(np.ptp(u), np.ptp(v), 1e-30)
    spacing = np.sqrt(max(np.ptp(u), 1e-30) * max(np.ptp(v), 1e-30) / u.size)
    width_points = ax.get_position().width * ax.figure.get_figwidth() * 72.0
    return float(np.clip((0.9 * width_points * spacing / extent) ** 2, 1.0, 200.0))


def plot_group_invariants(series, names=None, *, ax=None, colours=GROUP_COLOURS, band=True):
    """Group-averaged invariants over time with their spread (Figs. 12 and 14).

    Parameters
    ----------
    series : dict of label -> Dataset, or Dataset
        :func:`flowstruct.lagrangian.pairs.group_invariants` results, e.g.
        ``{"SPH": inv_sph, "passive": inv_tracers}``.
    names : sequence of str, optional
        Invariants drawn, one panel each; default ``P``, ``Q`` and ``R`` (those present).
    band : bool, default True
        Shade mean +- one standard deviation (a legend entry says so).
    """
    series = _as_dict(series, "group")
    first = series[next(iter(series))]
    if names is None:
        names = [n for n in ("P", "Q", "R") if n in first]
    fig, axes = _figure(ax, len(names), figsize=(4 * len(names), 3.4)) if ax is None \
        else _figure(ax, len(names))
    for g, (label, inv) in enumerate(series.items()):
        colour = colours[g % len(colours)]
        t = inv["time"].values
        for a, name in zip(axes, names):
            mean = inv[name].values
            a.plot(t, mean, color=colour, label=f"{label}: mean")
            if band and f"{name}_std" in inv:
                std = inv[f"{name}_std"].values
                a.fill_between(t, mean - std, mean + std, color=colour, alpha=0.2, lw=0,
                               label=f"{label}: mean $\\pm$ 1 s.d.")
    for a, name in zip(axes, names):
        units = unit_text(first[name].attrs.get("units", ""))
        a.set_xlabel("time [s]")
        a.set_ylabel(rf"$\langle {name} \rangle$" + (f" [{units}]" if units else ""))
        a.axhline(0.0, color="0.6", lw=0.5)
    # One legend, in the first panel, with every entry of every panel: a band drawn only in
    # a later panel (a group without the first invariant's spread) keeps its entry.
    entries = {}
    for a in axes:
        for handle, text in zip(*a.get_legend_handles_labels()):
            entries.setdefault(text, handle)
    axes[0].legend(list(entries.values()), list(entries), fontsize="small")
    return fig
