"""Candidate flow structures picked from the Eulerian classification (paper section IV).

The paper's Lagrangian test cases start from a 'core' particle chosen where the Eulerian
tools point at a structure: an elliptic (rotation dominated) core for Test Case II, and a
particle just upstream of a hyperbolic point for Test Case III. :func:`pick_core` makes that
choice a documented rule, so the choice is reproducible and not a hand-placed coordinate:

1. The frame's VGT is estimated, smoothed (eq. 28) and normalised (eq. 29); its invariants
   and Fig. 9 classes follow (:func:`flowstruct.classify_flow`).
2. Only fluid particles away from the free surface compete: at least ``margin`` (default
   2 h, one kernel support) from it, where the free surface is the fluid particles with
   fewer than ``surface_fraction`` (0.75) of the median number of fluid neighbours within
   2 h: there the kernel is cut and the VGT least reliable. Candidates must also be
   ``margin`` from every boundary particle, where the no-slip shear dominates the VGT.
   Hyperbolic points are sought just off the walls, between ``margin`` and ``2 margin``
   from a boundary particle, among the particles whose flow impinges on that wall (velocity
   within 60 degrees of the direction to the nearest boundary particle): an impinging jet's
   stagnation region (Fig. 8), not the slow tangential flow along a wall. In a scene
   without walls, anywhere.
3. Each candidate is scored by a local average over its 2 h neighbourhood, so that one noisy
   particle cannot win against a coherent region:
   - ``"elliptic"``: the mean of the normalised ``Q - P^2/3`` (rotation dominance, eq. 21),
     among particles classified rotation dominated;
   - ``"hyperbolic"``: among particles classified strain dominated (``Delta < 0``, eq.
     20), on a wall: the mean strain rate ``|S|`` (Frobenius norm of the symmetric part of
     the unnormalised VGT), largest where a jet is stopped by the wall; without walls, a
     free stagnation point, strained but slow: the mean of ``|S| h / (|v| + 0.05 v_95)``
     (``v_95`` the 95th percentile of the fluid speed, which keeps the still far field
     from winning).
4. With ``upstream > 0`` the core is the candidate fluid particle nearest to the point
   ``upstream`` metres from the winner against its neighbourhood's mean velocity: 'directly
   upstream of the hyperbolic point, right into the jet' (Test Case III).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from solver.core import schema

from ..eulerian.classify import ROTATION, STRAIN, classify_flow
from ..eulerian.invariants import invariants
from ..gradients.periodic import minimum_image, periodic_box, periodic_tree
from ..lagrangian.time_window import frame_index
from ..gradients import normalise_vgt, smooth_vgt, velocity_gradient
from ..api import public

STRUCTURES = ("elliptic", "hyperbolic")


def _local_mean(tree, values, radius):
    """Mean of ``values`` over the tree's points within ``radius`` of each (itself included)."""
    pairs = tree.query_pairs(radius, output_type="ndarray")
    total = values.astype(np.float64).copy()
    count = np.ones(values.size)
    for a, b in (pairs.T, pairs.T[::-1]):
        np.add.at(total, a, values[b])
        np.add.at(count, a, 1.0)
    return total / count


@public(accessor="dataset")
def pick_core(ds, structure="elliptic", *, time=None, eps_A=0.5, upstream=0.0, margin=None,
              surface_fraction=0.75):
    """The core particle of a candidate structure in one frame (rule in the module docstring).

    Parameters
    ----------
    ds : xarray.Dataset
        A history (:func:`flowstruct.open_history`); one frame is used. Periodic axes
        (attributes ``periodic``, ``domain_lower``, ``domain_upper``) are wrapped by
        minimum image in every distance.
    structure : {"elliptic", "hyperbolic"}
        Rotation dominated core (Test Case II) or strain dominated point (Test Case III).
    time : float, optional
        The frame nearest this time (default: the last frame, or ``ds`` if it has no time).
    eps_A : float
        Smoothing of eq. 28 before classifying (default 0.5, the paper's setting).
    upstream : float
        Distance [m] to move the core upstream of the structure (0: the structure itself).
    margin : float, optional
        Minimum distance from walls and the free surface (default ``2 h``).
    surface_fraction : float
        A fluid particle with fewer fluid neighbours than this fraction of the median is on
        the free surface.

    Returns
    -------
    xarray.Dataset
        Scalars ``particle`` (the core's id), ``score``, ``time``, and ``position``
        (``space``) of the core, ``structure_position`` of the winning structure particle,
        and ``candidates`` (how many particles competed); attributes state the rule.
    """
    if structure not in STRUCTURES:
        raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
    frame = _frame(ds, time)
    h = float(ds.attrs["smoothing_length"])
    margin = 2.0 * h if margin is None else float(margin)
    x = frame.position.values
    exists = np.isfinite(x).all(axis=1)
    fluid_rows = np.flatnonzero(exists & (frame.kind.values == schema.KIND_FLUID))
    walls = x[exists & (frame.kind.values == schema.KIND_BOUNDARY)]
    period = periodic_box(frame.attrs, x.shape[1]).period
    fluid_x = x[fluid_rows]
    velocity = frame.velocity.values[fluid_rows]
    tree = periodic_tree(fluid_x, period)
    interior = _interior(tree, fluid_x, walls, 2.0 * h, margin, surface_fraction)
    A = velocity_gradient(frame)
    if eps_A:
        A = smooth_vgt(A, frame, eps_A)
    value, wanted = _structure_value(structure, A, fluid_rows, velocity, h, walls.size > 0)
    score = _local_mean(tree.tree, value, 2.0 * h)
    candidates = interior & wanted
    if structure == "hyperbolic" and walls.size:
        candidates &= _impinging_near_wall(fluid_x, velocity, walls, period, 2.0 * margin)
    if not candidates.any():
        raise ValueError(
            f"pick_core: no interior fluid particle is {structure} "
            f"({'rotation' if structure == 'elliptic' else 'strain'} dominated) at least "
            f"{margin:.3g} m from the walls and the free surface (hyperbolic points: "
            f"within {2 * margin:.3g} m of a wall, flowing onto it) at t = "
            f"{float(frame.time):.6g} s")
    best = np.flatnonzero(candidates)[np.argmax(score[candidates])]
    core = best
    if upstream > 0.0:
        core = _upstream_of(best, tree, fluid_x, velocity, interior, upstream, 2.0 * h)
    return _core_dataset(frame, fluid_rows, core, best, score[best], int(candidates.sum()),
                         {"structure": structure, "eps_A": eps_A, "upstream": upstream,
                          "margin": margin, "walls": walls.size > 0})


def _frame(ds, time):
    """The frame nearest ``time`` (default the last), loaded."""
    if "time" in ds.dims:
        k = -1 if time is None else frame_index(ds, time, what="pick_core: time")
        frame = ds.isel(time=k)
    else:
        frame = ds
    return frame.load()


def _interior(tree, fluid_x, walls, support, margin, surface_fraction):
    """Fluid particles at least ``margin`` from the free surface (fewer than
    ``surface_fraction`` of the median neighbour count within ``support``) and the walls."""
    counts = np.array([len(n) for n in tree.tree.query_ball_point(tree.wrap(fluid_x),
                                                                  support)])
    surface = counts < surface_fraction * np.median(counts)
    excluded = np.concatenate([fluid_x[surface], walls])
    if not excluded.size:
        return np.ones(fluid_x.shape[0], dtype=bool)
    near = periodic_tree(excluded, tree.period)
    distance, _ = near.tree.query(near.wrap(fluid_x))
    return distance >= margin


def _impinging_near_wall(fluid_x, velocity, walls, period, reach):
    """Fluid particles within ``reach`` of a wall whose velocity points at it (within 60
    degrees of the direction to the nearest boundary particle)."""
    near = periodic_tree(walls, period)
    distance, nearest = near.tree.query(near.wrap(fluid_x))
    towards = minimum_image(walls[near.index[nearest]] - fluid_x, period) / np.maximum(
        distance, 1e-300)[:, None]
    impinging = np.einsum("ij,ij->i", velocity, towards) > 0.5 * np.linalg.norm(velocity,
                                                                               axis=1)
    return (distance < reach) & impinging


def _structure_value(structure, A, fluid_rows, velocity, h, walls):
    """Per fluid particle: the quantity whose local mean scores it (module docstring, 3)
    and whether its Fig. 9 class is the one the structure wants."""
    inv = invariants(normalise_vgt(A))
    flow_class = classify_flow(inv).values[fluid_rows]
    if structure == "elliptic":
        P = inv["P"].values[fluid_rows]
        value = inv["Q"].values[fluid_rows] - P * P / 3.0
        wanted = flow_class == ROTATION
    else:
        a = A.values[fluid_rows]
        strain = np.sqrt(np.sum((0.5 * (a + np.swapaxes(a, -1, -2))) ** 2, axis=(-1, -2)))
        speed = np.linalg.norm(velocity, axis=1)
        v95 = np.percentile(speed, 95) if speed.size else 0.0
        value = strain if walls else strain * h / (speed + 0.05 * v95 + 1e-300)
        wanted = flow_class == STRAIN
    return np.where(np.isfinite(value), value, 0.0), wanted


def _upstream_of(best, tree, fluid_x, velocity, interior, upstream, support):
    """The interior fluid particle nearest the point ``upstream`` metres from ``best``
    against its neighbourhood's mean velocity (``best`` itself if that flow is still)."""
    near = tree.index[tree.tree.query_ball_point(tree.wrap(fluid_x[best]), support)]
    direction = velocity[near].mean(axis=0)
    norm = np.linalg.norm(direction)
    if not norm > 0.0:
        return best
    target = fluid_x[best] - upstream * direction / norm
    pool = np.flatnonzero(interior)
    offsets = minimum_image(fluid_x[pool] - target, tree.period)
    return pool[np.argmin(np.linalg.norm(offsets, axis=1))]


def _core_dataset(frame, fluid_rows, core, best, score, candidates, setting):
    """:func:`pick_core`'s result (``setting``: its keywords, and whether there are walls)."""
    x = frame.position.values[fluid_rows]
    ids = frame.particle.values[fluid_rows]
    space = frame.space.values if "space" in frame.coords else np.arange(x.shape[1])
    if setting["structure"] == "elliptic":
        ranked = "Q - P^2/3 (rotation dominated)"
    elif setting["walls"]:
        ranked = "|S| (strain dominated, flowing onto a wall)"
    else:
        ranked = "|S| h / (|v| + 0.05 v_95) (strain dominated)"
    return xr.Dataset(
        {
            "particle": ((), ids[core]),
            "score": ((), score),
            "position": (("space",), x[core]),
            "structure_position": (("space",), x[best]),
            "candidates": ((), candidates),
            "time": ((), float(frame.time) if "time" in frame.coords else np.nan),
        },
        coords={"space": space},
        attrs={"structure": setting["structure"], "eps_A": setting["eps_A"],
               "upstream": setting["upstream"], "margin": setting["margin"],
               "rule": "max over interior fluid particles of the 2h-local mean of "
                       + ranked + "; see flowstruct.structures.cores"},
    )
