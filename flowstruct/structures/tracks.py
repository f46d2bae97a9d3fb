"""Flow structures followed in time through the particles they share (``docs/method.md §7``).

SPH particles are Lagrangian: particle ``p`` of frame ``k`` is particle ``p`` of frame
``k + 1``. Structure ``a`` of frame ``k`` and ``b`` of frame ``k + 1`` are linked when

    overlap(a, b) = shared(a, b) / min(n_a, n_b) >= threshold      (default 0.5)

with ``shared`` the particles labelled ``a`` in frame ``k`` and ``b`` in frame ``k + 1`` and
``n`` the structures' sizes. Dividing by the smaller size, not the union (Jaccard), keeps a
merger linked to both parents: two equal vortices merging into one share half the merged
structure each, a Jaccard index of at most 0.5 that a threshold would have to sit just
under, while the fraction of each parent found in the child stays near 1. Particles cross
a structure's boundary as the classification flickers; the threshold of 0.5 tolerates a
structure losing half its particles between two frames.

Tracks: a structure continues the track of its predecessor when each is the other's
largest link (most shared particles); every other structure starts a new track. Events,
each at the frame where it is seen:

* ``birth``: a structure with no predecessor (not in the first frame: those are censored);
* ``death``: a structure with no successor, at its last frame (not in the last frame);
* ``merge``: a structure with two or more predecessors; ``track`` is the merged
  structure's track, ``tracks`` its predecessors';
* ``split``: a structure with two or more successors, at the successors' frame; ``track``
  is the structure's, ``tracks`` its successors'.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..api import public

EVENTS = ("birth", "death", "merge", "split")


def overlap_links(before, after, threshold):
    """Links between the structures of two frames' labels: ``(a, b, shared)`` arrays of
    the linked pairs (module docstring's rule)."""
    both = (before >= 0) & (after >= 0)
    n0 = int(before.max()) + 1 if before.size else 0
    n1 = int(after.max()) + 1 if after.size else 0
    if not both.any():
        return (np.zeros(0, np.int64),) * 3
    key = before[both].astype(np.int64) * max(n1, 1) + after[both]
    pair, shared = np.unique(key, return_counts=True)
    a, b = pair // max(n1, 1), pair % max(n1, 1)
    size0 = np.bincount(before[before >= 0], minlength=n0)
    size1 = np.bincount(after[after >= 0], minlength=n1)
    keep = shared >= threshold * np.minimum(size0[a], size1[b])
    return a[keep], b[keep], shared[keep]


def _largest(source, target, shared, count):
    """For each of ``count`` sources, the target with the most shared particles (-1)."""
    best = np.full(count, -1, dtype=np.int64)
    most = np.zeros(count, dtype=np.int64)
    for s, t, n in zip(source, target, shared):
        if n > most[s] or (n == most[s] and best[s] >= 0 and t < best[s]):
            best[s], most[s] = t, n
    return best


def _step(track_before, after_count, links, next_track):
    """Tracks of the next frame's structures, and its events (kind, track, tracks)."""
    a, b, shared = links
    n0 = track_before.size
    main_succ = _largest(a, b, shared, n0)
    main_pred = _largest(b, a, shared, after_count)
    track_after = np.full(after_count, -1, dtype=np.int64)
    for s in range(after_count):
        p = main_pred[s]
        if p >= 0 and main_succ[p] == s:
            track_after[s] = track_before[p]
        else:
            track_after[s] = next_track
            next_track += 1
    events = []
    preds = [a[b == s] for s in range(after_count)]
    succs = [b[a == p] for p in range(n0)]
    for s in range(after_count):
        if preds[s].size == 0:
            events.append(("birth", track_after[s], [track_after[s]]))
        elif preds[s].size > 1:
            events.append(("merge", track_after[s], sorted(track_before[preds[s]])))
    for p in range(n0):
        if succs[p].size > 1:
            events.append(("split", track_before[p], sorted(track_after[succs[p]])))
    return track_after, next_track, events


def _frame_labels(labels, t):
    return np.asarray(labels.isel(time=t).values)


@public(accessor="dataset", fields=("track",))
def track_structures(ds, labels, *, threshold=0.5):
    """Link the structures of consecutive frames into tracks, with their events.

    Parameters
    ----------
    ds : xarray.Dataset or None
        The history (its ``time`` coordinate is used where ``labels`` has none).
    labels : xarray.DataArray
        From :func:`flowstruct.label_structures`, ``(time, particle)``; frames are read one
        pair at a time (lazy labels are computed once each).
    threshold : float
        Least overlap ``shared / min(n_a, n_b)`` that links two structures (see the module
        docstring).

    Returns
    -------
    xarray.Dataset
        ``track (time, structure)``: the track of each structure, ``-1`` where a frame has
        fewer structures; ``track_start`` / ``track_end`` (dim ``track_id``): first and
        last frame time of each track; events on dim ``event``: ``event_kind`` (CF flag:
        0 birth, 1 death, 2 merge, 3 split), ``event_time``, ``event_track`` and
        ``event_tracks (event, member)`` (-1 padded), as in the module docstring.
    """
    if "time" in labels.coords:
        times = labels["time"].values
    elif ds is not None and "time" in ds.coords:
        times = ds["time"].values
    else:
        times = np.arange(labels.sizes["time"], dtype=np.float64)
    nt = labels.sizes["time"]
    before = _frame_labels(labels, 0)
    track_frames = [np.arange(int(before.max()) + 1 if before.size else 0, dtype=np.int64)]
    next_track = track_frames[0].size
    events = []
    for t in range(1, nt):
        after = _frame_labels(labels, t)
        count = int(after.max()) + 1 if after.size else 0
        links = overlap_links(before, after, threshold)
        track, next_track, found = _step(track_frames[-1], count, links, next_track)
        events += [(kind, times[t], tr, members) for kind, tr, members in found]
        alive = set(links[0].tolist())
        events += [("death", times[t - 1], track_frames[-1][p], [track_frames[-1][p]])
                   for p in range(track_frames[-1].size) if p not in alive]
        track_frames.append(track)
        before = after
    return _tracks_dataset(track_frames, events, times, next_track, threshold)


def _tracks_dataset(track_frames, events, times, n_tracks, threshold):
    count = max((f.size for f in track_frames), default=0)
    track = np.full((len(track_frames), count), -1, dtype=np.int64)
    for t, f in enumerate(track_frames):
        track[t, :f.size] = f
    start = np.full(n_tracks, np.nan)
    end = np.full(n_tracks, np.nan)
    for t in range(len(track_frames) - 1, -1, -1):
        start[track_frames[t]] = times[t]
    for t in range(len(track_frames)):
        end[track_frames[t]] = times[t]
    events.sort(key=lambda e: (e[1], EVENTS.index(e[0]), e[2]))
    width = max((len(e[3]) for e in events), default=1)
    members = np.full((len(events), width), -1, dtype=np.int64)
    for i, e in enumerate(events):
        members[i, :len(e[3])] = e[3]
    flag = {"long_name": "structure event", "flag_values": np.arange(4, dtype=np.int8),
            "flag_meanings": " ".join(EVENTS)}
    return xr.Dataset(
        {
            "track": (("time", "structure"), track,
                      {"long_name": "track of the structure (-1: none)", "units": "1"}),
            "track_start": (("track_id",), start,
                            {"long_name": "time of the track's first frame", "units": "s"}),
            "track_end": (("track_id",), end,
                          {"long_name": "time of the track's last frame", "units": "s"}),
            "event_kind": (("event",), np.array([EVENTS.index(e[0]) for e in events],
                                                dtype=np.int8), flag),
            "event_time": (("event",), np.array([e[1] for e in events], dtype=np.float64),
                           {"long_name": "time of the frame the event is seen in",
                            "units": "s"}),
            "event_track": (("event",), np.array([e[2] for e in events], dtype=np.int64),
                            {"long_name": "track the event belongs to", "units": "1"}),
            "event_tracks": (("event", "member"), members,
                             {"long_name": "tracks involved: a merger's predecessors, a "
                                           "split's successors (-1 padded)", "units": "1"}),
        },
        coords={"time": times, "structure": np.arange(count),
                "track_id": np.arange(n_tracks)},
        attrs={"overlap": "shared / min(n_a, n_b)", "threshold": float(threshold),
               "comment": "see flowstruct.structures.tracks"},
    )


def events_table(tracks):
    """The events of :func:`track_structures` as a list of dicts (time, kind, track,
    tracks), for printing."""
    rows = []
    for i in range(tracks.sizes["event"]):
        members = tracks.event_tracks.values[i]
        rows.append({"time": float(tracks.event_time.values[i]),
                     "kind": EVENTS[int(tracks.event_kind.values[i])],
                     "track": int(tracks.event_track.values[i]),
                     "tracks": [int(m) for m in members if m >= 0]})
    return rows


def particle_tracks(labels, tracks):
    """The track of every particle in every frame, ``(time, particle)``, ``-1`` for none:
    ``tracks.track[t, labels[t, p]]`` (e.g. the ``track`` field of a VTK export next to
    the ``structure`` labels). Lazy labels stay lazy, frame by frame."""
    table = tracks.track.values

    def lookup(label, frame):
        out = np.full(label.shape, -1, dtype=np.int64)
        frame = np.broadcast_to(frame, label.shape[:-1])
        for index in np.ndindex(label.shape[:-1]):
            row, hit = table[frame[index]], label[index] >= 0
            out[index][hit] = row[label[index][hit]]
        return out

    frame = xr.DataArray(np.arange(labels.sizes["time"]), dims=("time",))
    if labels.chunks is not None:
        frame = frame.chunk({"time": labels.chunks[labels.dims.index("time")]})
    result = xr.apply_ufunc(lookup, labels, frame, input_core_dims=[["particle"], []],
                            output_core_dims=[["particle"]], dask="parallelized",
                            output_dtypes=[np.int64])
    result.name = "track"
    result.attrs = {"long_name": "track of the structure the particle is in (-1: none)",
                    "units": "1"}
    return result
