"""The periodic box of a history, read once from its attributes, and the minimum image.

A history declares periodic axes with the attributes ``periodic`` (one flag per axis) and
``domain_lower`` / ``domain_upper`` (``data_schema.md``). Every analysis that measures a
separation (the VGT's neighbour search, pairs, FTLE, structures) reads the box through
:func:`periodic_box`, so the attributes are parsed and checked in one place; a period given
by the user (``ftle_from_flow_map(period=...)``) is checked by :func:`periods`. The
nearest-neighbour queries of pairs, FTLE and structures go through :func:`periodic_tree`
(:func:`solver.core.neighbours.periodic_tree`, the core's tree beside its cell lists),
which wraps the points (and later queries) into the box once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The periodic tree is the core's pairs API (re-exported: structures, FTLE and pairs use it).
from solver.core.neighbours import PeriodicTree, minimum_image_array, periodic_tree  # noqa: F401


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

    ``period`` is per axis, 0 on a non-periodic axis (:attr:`PeriodicBox.period`): the pair
    loops' :func:`solver.core.neighbours.minimum_image`, applied by
    :func:`solver.core.neighbours.minimum_image_array`.
    """
    period = np.asarray(period, dtype=np.float64)
    if not np.any(period > 0):
        return delta
    return minimum_image_array(delta, period)


def periods(period, dimension: int) -> np.ndarray:
    """A user-given per-axis period checked and normalised like :attr:`PeriodicBox.period`.

    ``None`` means no periodic axis; 0, NaN, infinite or negative entries mark a
    non-periodic axis (stored as 0). Raises ValueError unless there are ``dimension``
    entries.
    """
    if period is None:
        return np.zeros(dimension)
    period = np.asarray(period, dtype=np.float64).reshape(-1)
    if period.size != dimension:
        raise ValueError(f"period must have {dimension} entries (0 for a non-periodic axis), "
                         f"got {period}")
    return np.where(np.isfinite(period) & (period > 0), period, 0.0)
