"""The periodic box of a history, read once from its attributes, and the minimum image.

A history declares periodic axes with the attributes ``periodic`` (one flag per axis) and
``domain_lower`` / ``domain_upper`` (``data_schema.md``). Every analysis that measures a
separation (the VGT's neighbour search, pairs, FTLE, structures) reads the box through
:func:`periodic_box`, so the attributes are parsed and checked in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PeriodicBox:
    """Which axes wrap, and the domain they wrap on.

    ``periodic`` is one bool per axis; ``lower`` and ``upper`` are the domain bounds, or
    ``None`` when the history gives none (allowed only when no axis is periodic).
    """

    periodic: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None

    @property
    def period(self) -> np.ndarray:
        """Per-axis period: the domain length on periodic axes, 0 elsewhere."""
        if not self.periodic.any():
            return np.zeros(self.periodic.size)
        return np.where(self.periodic, self.upper - self.lower, 0.0)


def periodic_box(attrs, dimension: int) -> PeriodicBox:
    """The :class:`PeriodicBox` of a history from its attributes (``ds.attrs``).

    Raises ValueError, naming the attribute, when ``periodic`` has the wrong number of
    entries or a periodic history lacks ``domain_lower`` / ``domain_upper``.
    """
    periodic = np.zeros(dimension, dtype=bool)
    if "periodic" in attrs:
        periodic = np.atleast_1d(np.asarray(attrs["periodic"])).astype(bool)
        if periodic.size != dimension:
            raise ValueError(f"attribute 'periodic' must have {dimension} entries, got {periodic}")
    lower = upper = None
    if "domain_lower" in attrs and "domain_upper" in attrs:
        lower = np.atleast_1d(np.asarray(attrs["domain_lower"], dtype=np.float64))
        upper = np.atleast_1d(np.asarray(attrs["domain_upper"], dtype=np.float64))
    if periodic.any() and lower is None:
        raise ValueError(
            "a periodic Dataset needs the attributes 'domain_lower' and 'domain_upper'")
    return PeriodicBox(periodic, lower, upper)


def minimum_image(delta, period):
    """Separations ``delta`` (``(..., dim)``) wrapped to the nearest periodic image.

    ``period`` is per axis, 0 on a non-periodic axis (:attr:`PeriodicBox.period`). The
    compiled scalar form used inside pair loops is :func:`solver.core.neighbours.minimum_image`.
    """
    period = np.asarray(period, dtype=np.float64)
    wrap = period > 0
    if not wrap.any():
        return delta
    p = np.where(wrap, period, 1.0)
    return np.where(wrap, delta - p * np.floor(delta / p + 0.5), delta)
