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

#: The paper's colours: trajectories (Figs. 10, 13) and couples (Figs. 11, 15).
GROUP_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:purple")
COUPLE_COLOURS = ("black", "tab:blue", "tab:red", "tab:green")


def _figure(ax, ncols=1, **kw):
    import matplotlib.pyplot as plt

    if ax is None:
        fig, axes = plt.subplots(1, ncols, squeeze=False, **kw)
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
    """
    groups = _as_dict(groups, "particles")
    n_panels = len(groups) if side_by_side else 1
    fig, axes = _figure(ax, n_panels, figsize=(4.5 * n_panels, 4), sharex=True, sharey=True) \
        if ax is None else _figure(ax, n_panels)
    for g, (label, ids) in enumerate(groups.items()):
        a = axes[g if side_by_side else 0]
        colour = colours[g % len(colours)]
        pos = ds["position"].sel({schema.PARTICLE_DIM: np.asarray(ids)})
        u = np.asarray(pos.sel({schema.SPACE_DIM: plane[0]}).values)  # (time, particle)
        v = np.asarray(pos.sel({schema.SPACE_DIM: plane[1]}).values)
        for p in range(u.shape[1]):
            a.plot(u[:, p], v[:, p], color=colour, lw=linewidth, alpha=alpha,
                   label=label if p == 0 else None)
        if mark_start and u.shape[1]:
            first = np.argmax(np.isfinite(u), axis=0)
            cols = np.arange(u.shape[1])
            a.plot(u[first, cols], v[first, cols], "o", color=colour, ms=2)
        a.set_xlabel(f"{plane[0]} [m]")
        a.set_ylabel(f"{plane[1]} [m]")
        a.set_aspect("equal", adjustable="box")
        if side_by_side:
            a.set_title(label)
    if not side_by_side:
        axes[0].legend()
    return fig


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
        Logarithmic dispersion axis (the couple kinds differ by orders of magnitude).
    """
    dispersion = _as_dict(dispersion, "couples")
    ftle = None if ftle is None else _as_dict(ftle, "couples")
    n_panels = 1 if ftle is None else 2
    fig, axes = _figure(ax, n_panels, figsize=(5 * n_panels, 3.8)) if ax is None \
        else _figure(ax, n_panels)
    for c, (label, da) in enumerate(dispersion.items()):
        t = da["elapsed"].values if "elapsed" in da.coords else da["time"].values
        axes[0].plot(t, da.values, color=colours[c % len(colours)], label=label)
    axes[0].set_xlabel("time since pairing [s]")
    axes[0].set_ylabel(f"D [{dispersion[next(iter(dispersion))].attrs.get('units', 'm')}]")
    if log:
        axes[0].set_yscale("log")
    axes[0].legend()
    axes[0].set_title("relative dispersion (eq. 30)")
    if ftle is not None:
        for c, (label, da) in enumerate(ftle.items()):
            mean = _mean_over_pairs(da)
            t = da["elapsed"].values if "elapsed" in da.coords else da["time"].values
            axes[1].plot(t, mean.values, color=colours[c % len(colours)], label=label)
        axes[1].set_xlabel("time since pairing [s]")
        axes[1].set_ylabel("FTLE [s-1]")
        axes[1].legend()
        axes[1].set_title("pair FTLE (eq. 31), mean over couples")
    fig.tight_layout()
    return fig


def plot_ftle_field(ftle, positions=None, *, ds=None, shape=None, plane=("x", "y"), ax=None,
                    cmap="viridis", colorbar=True, size=2.0, vmin=None, vmax=None):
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
    """
    import matplotlib.pyplot as plt

    values = np.asarray(getattr(ftle, "values", ftle), dtype=np.float64)
    if positions is None:
        if ds is None:
            raise ValueError("plot_ftle_field: give positions, or ds for a ftle_field result")
        times = ds["time"].values
        k = int(np.argmin(np.abs(times - float(ftle.attrs["t0"]))))
        frame = ds["position"].isel(time=k).sel({schema.PARTICLE_DIM: ftle["particle"].values})
        positions = np.stack([frame.sel({schema.SPACE_DIM: c}).values for c in plane], axis=1)
        axes_index = (0, 1)
    else:
        positions = np.asarray(positions, dtype=np.float64)
        labels = schema.COMPONENTS[: positions.shape[1]]
        axes_index = tuple(labels.index(c) for c in plane)
    fig, axes = _figure(ax, 1, figsize=(7, 3.8)) if ax is None else _figure(ax, 1)
    a = axes[0]
    u, v = positions[:, axes_index[0]], positions[:, axes_index[1]]
    if shape is not None:
        ny, nx = shape
        artist = a.pcolormesh(u.reshape(ny, nx), v.reshape(ny, nx), values.reshape(ny, nx),
                              cmap=cmap, shading="nearest", vmin=vmin, vmax=vmax)
    else:
        keep = np.isfinite(values)
        artist = a.scatter(u[keep], v[keep], c=values[keep], s=size, cmap=cmap, vmin=vmin,
                           vmax=vmax, linewidths=0)
    a.set_aspect("equal")
    a.set_xlabel(f"{plane[0]} [m]")
    a.set_ylabel(f"{plane[1]} [m]")
    attrs = getattr(ftle, "attrs", {})
    if "T" in attrs:
        a.set_title(f"{attrs.get('direction', '')} FTLE, T = {attrs['T']:g} s")
    if colorbar:
        plt.colorbar(artist, ax=a, label="FTLE [s-1]")
    return fig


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
        Shade mean +- one standard deviation.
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
            a.plot(t, mean, color=colour, label=label)
            if band and f"{name}_std" in inv:
                std = inv[f"{name}_std"].values
                a.fill_between(t, mean - std, mean + std, color=colour, alpha=0.2, lw=0)
    for a, name in zip(axes, names):
        units = first[name].attrs.get("units", "")
        a.set_xlabel("time [s]")
        a.set_ylabel(f"<{name}>" + (f" [{units}]" if units and units != "1" else ""))
        a.axhline(0.0, color="0.6", lw=0.5)
    axes[0].legend()
    fig.tight_layout()
    return fig
