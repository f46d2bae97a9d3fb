"""Times asked of a history: the frame nearest a time, refused when the time lies outside
the history.

Every function that takes a time or a time window (:func:`flowstruct.ftle_field`,
:func:`flowstruct.lavd`, :func:`flowstruct.lavd_eddies`, :func:`flowstruct.make_pairs`
and so :func:`flowstruct.pair_ftle` and :func:`flowstruct.relative_dispersion` through
their pairs, :func:`flowstruct.pick_core`) picks frames with :func:`frame_index`. A time
more than half a frame interval beyond the first or the last frame is an error naming the
history's time range: a window silently shortened to the history's end would give a
Lagrangian measure of another horizon (a wrong FTLE ``T``, a shorter LAVD integral) with
nothing to show it (``docs/method.md §7``).
"""

from __future__ import annotations

import numpy as np


def frame_times(ds) -> np.ndarray:
    """The frame times of ``ds`` [s] as float64 (ValueError when it has none)."""
    times = np.atleast_1d(np.asarray(ds["time"].values, dtype=np.float64))
    if times.size == 0:
        raise ValueError("the Dataset has no frames")
    return times


def tolerance(times) -> float:
    """How far [s] a requested time may lie outside the frames: half the largest frame
    interval (a time that rounds to the first or last frame), or a relative 1e-9 of the
    time for a single frame."""
    if times.size > 1:
        return 0.5 * float(np.max(np.diff(times)))
    return 1e-9 * max(abs(float(times[0])), 1.0)


def frame_index(ds, t, *, what="time") -> int:
    """Index of the frame of ``ds`` nearest ``t`` (the first of equals).

    Parameters
    ----------
    ds : xarray.Dataset
        A history with a ``time`` coordinate [s].
    t : float
        The requested time [s].
    what : str
        How the caller names ``t`` in its message, e.g. ``"ftle_field: t1"``.

    Raises
    ------
    ValueError
        When ``t`` is not finite, or lies more than :func:`tolerance` outside the history's
        time range; the message names the range and the number of frames.
    """
    times = frame_times(ds)
    t = float(t)
    slack = tolerance(times)
    if not (np.isfinite(t) and times[0] - slack <= t <= times[-1] + slack):
        raise ValueError(f"{what} = {t!r} s is outside the history's time range "
                         f"{times[0]:.6g} to {times[-1]:.6g} s ({times.size} frames); "
                         "expected a time within it (a window is never shortened to fit)")
    return int(np.argmin(np.abs(times - t)))
