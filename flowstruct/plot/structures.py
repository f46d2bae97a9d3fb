"""Figures of tracked flow structures (matplotlib; every function returns a Figure);
the structures, properties and tracks they draw: ``docs/method.md §7``.

:func:`plot_structure_tracks` is meant to be re-exported as
``flowstruct.plot.plot_structure_tracks`` (:mod:`flowstruct.plot`).
"""

from __future__ import annotations

import numpy as np

from .style import axis_label, unit_text, view_plane
from ..structures.tracks import EVENTS

_MARKERS = {"birth": ("o", "birth"), "death": ("x", "death"), "merge": ("*", "merge"),
            "split": ("^", "split")}


def _colour_values(properties, colour):
    if colour is None:
        colour = "circulation" if "circulation" in properties else "volume"
    values = properties[colour]
    if "space" in values.dims:  # a vector (3D mean vorticity): its last component
        values = values.isel(space=-1)
    return colour, values


def _default_plane(properties):
    labels = [str(s) for s in properties["space"].values]
    if len(labels) == 2:
        return tuple(labels)
    xyz = properties.centroid.values.reshape(-1, len(labels))
    extent = np.nanmax(xyz, axis=0) - np.nanmin(xyz, axis=0) if np.isfinite(xyz).any() \
        else None
    return view_plane(labels, properties.attrs.get("gravity"), extent)[0]


def _event_points(properties, tracks, plane):
    """(kind, x, y) of each event, at the centroid of its track in its frame."""
    out = []
    track = tracks.track.values
    times = properties["time"].values
    centroid = properties.centroid.sel(space=list(plane)).values
    for i in range(tracks.sizes.get("event", 0)):
        t = int(np.argmin(np.abs(times - tracks.event_time.values[i])))
        hit = np.flatnonzero(track[t] == tracks.event_track.values[i])
        if hit.size:
            out.append((EVENTS[int(tracks.event_kind.values[i])],) + tuple(centroid[t, hit[0]]))
    return out


def _step_limit(properties, plane, max_jump):
    """Per drawn axis, the longest step drawn (half the period on periodic axes)."""
    if max_jump is not None:
        return np.full(2, float(max_jump))
    period = np.asarray(properties.attrs.get("period", np.zeros(properties.sizes["space"])))
    axes = [list(properties["space"].values).index(p) for p in plane]
    return np.where(period[axes] > 0, 0.5 * period[axes], np.inf)


def _draw_steps(ax, path, limit, style):
    for k in range(len(path) - 1):
        if (np.abs(path[k + 1] - path[k]) <= limit).all():
            ax.plot(*path[k:k + 2].T, style, color="0.6", lw=0.8, zorder=1)


def _draw_links(ax, properties, tracks, plane):
    """Dashed lines from a merger's predecessors to it, and from a split to its parts."""
    track = tracks.track.values
    times = properties["time"].values
    xy = properties.centroid.sel(space=list(plane)).values
    for i in range(tracks.sizes.get("event", 0)):
        kind = EVENTS[int(tracks.event_kind.values[i])]
        if kind not in ("merge", "split"):
            continue
        t = int(np.argmin(np.abs(times - tracks.event_time.values[i])))
        if t == 0:
            continue
        ends = (t - 1, t) if kind == "merge" else (t, t - 1)
        here = np.flatnonzero(track[ends[1]] == tracks.event_track.values[i])
        for other in tracks.event_tracks.values[i]:
            there = np.flatnonzero(track[ends[0]] == other)
            if here.size and there.size:
                ax.plot(*np.array([xy[ends[0], there[0]], xy[ends[1], here[0]]]).T, "--",
                        color="0.4", lw=0.8, zorder=1)


def plot_structure_tracks(properties, tracks, *, colour=None, plane=None, ax=None,
                          cmap="RdBu_r", max_jump=None):
    """Tracks of structure centroids, coloured by circulation (or another property).

    Parameters
    ----------
    properties : xarray.Dataset
        :func:`flowstruct.structure_properties`.
    tracks : xarray.Dataset
        :func:`flowstruct.track_structures` of the same labels.
    colour : str, optional
        Variable of ``properties`` to colour by (default ``circulation`` in 2D, else
        ``volume``; a vector's last component, e.g. ``mean_vorticity``'s z).
    plane : pair of str, optional
        The two ``space`` labels to draw. Default: in 2D both; in 3D the side view chosen
        from the ``gravity`` attribute (:func:`flowstruct.plot.style.view_plane`: x-z for
        a dam break), else the plane normal to the centroids' least extent.
    max_jump : float, optional
        A track's step longer than this is not drawn; default: steps across a periodic
        boundary (longer than half the period, from ``properties.attrs["period"]``) are not
        drawn, all others are.

    Returns
    -------
    matplotlib.figure.Figure
        Lines per track, points coloured by ``colour`` with a colour bar, and markers at
        births, deaths, mergers and splits.
    """
    import matplotlib.pyplot as plt

    if plane is None:
        plane = _default_plane(properties)
    plane = tuple(plane)
    name, values = _colour_values(properties, colour)
    fig = ax.figure if ax is not None else plt.figure(figsize=(6.4, 5.2))
    ax = ax if ax is not None else fig.add_subplot()
    xy = properties.centroid.sel(space=list(plane)).values  # (time, structure, 2)
    track = tracks.track.values
    value = values.values
    finite = np.isfinite(xy).all(axis=-1)
    for tid in np.unique(track[track >= 0]):
        t, s = np.nonzero(track == tid)
        _draw_steps(ax, xy[t, s], _step_limit(properties, plane, max_jump), "-")
    _draw_links(ax, properties, tracks, plane)
    limit = np.nanmax(np.abs(value)) if np.isfinite(value).any() else 1.0
    diverging = np.nanmin(value) < 0 if np.isfinite(value).any() else False
    points = ax.scatter(xy[..., 0][finite], xy[..., 1][finite], c=value[finite], s=12,
                        cmap=cmap if diverging else "viridis", zorder=2,
                        vmin=-limit if diverging else None, vmax=limit if diverging else None)
    units = unit_text(values.attrs.get("units", ""))
    fig.colorbar(points, ax=ax, label=f"{name} [{units}]" if units else name)
    for kind, (marker, label) in _MARKERS.items():
        at = [(x, y) for k, x, y in _event_points(properties, tracks, plane) if k == kind]
        if at:
            # open markers drawn by their edge, line markers (x) by their colour
            style = ({"facecolors": "none", "edgecolors": "k"} if marker in "o^"
                     else {"c": "k"})
            ax.scatter(*np.array(at).T, marker=marker, s=60, label=label, zorder=3, **style)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(axis_label(plane[0], "m"))
    ax.set_ylabel(axis_label(plane[1], "m"))
    ax.set_aspect("equal", adjustable="datalim")
    kind = str(properties.attrs.get("kind", "structure")).replace("_", " ")
    ax.set_title(f"{kind} structure tracks")
    return fig
