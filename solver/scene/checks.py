"""Checks that involve several keys: boxes, blocks against the domain and the walls,
periodicity, the inlet and the tracers, and initial fields that need gravity or a large
enough c_s. Each key was read and range-checked alone before (:mod:`solver.scene.values`).
"""

from __future__ import annotations

import math

from solver.core.kernels import SUPPORT
from solver.core.neighbours import VERLET_SKIN

from .errors import Context
from .model import AXES, TOL, Block, Domain, Scene, Wall, lattice_count


def check_inlet_values(values: dict, ctx: Context) -> None:
    """The keys of ``[inlet]`` together: one way to close it at most."""
    if "close_level" in values and "close_time" in values:
        raise ctx.problem("inlet", "expected at most one of inlet.close_level (a fill "
                                   "level [m]) and inlet.close_time (a time [s])")


def check_tracer_values(values: dict, ctx: Context) -> None:
    """The keys of ``[tracers]`` together: exactly one core."""
    if ("core" in values) == ("core_particle" in values):
        raise ctx.problem("tracers", "expected exactly one of tracers.core (a point) and "
                                     "tracers.core_particle (a particle id)")


def check_scene(scene: Scene, ctx: Context) -> None:
    """Checks that involve several keys: boxes, blocks against the domain and the walls,
    periodicity, and initial fields that need gravity or a large enough c_s."""
    _check_box("domain", scene.domain, ctx)
    _check_blocks(scene, ctx)
    _check_walls(scene, ctx)
    _check_moving_walls(scene, ctx)
    _check_periodic(scene, ctx)
    _check_inlet(scene, ctx)
    _check_tracers(scene, ctx)
    _check_gravity_ramp(scene, ctx)


def _check_gravity_ramp(scene: Scene, ctx: Context) -> None:
    """A gravity ramp needs gravity to ramp."""
    if scene.numerics.gravity_ramp_time > 0.0 and (scene.gravity is None
                                                   or not any(scene.gravity)):
        raise ctx.problem("numerics.gravity_ramp_time",
                          f"{scene.numerics.gravity_ramp_time!r} ramps gravity, but the scene "
                          "has none: expected a [gravity] table with g != 0 (or 0 here)")


def _check_inlet(scene: Scene, ctx: Context) -> None:
    """The nozzle inside the domain, wide enough for a particle, and a level it can reach."""
    inlet = scene.inlet
    if inlet is None:
        return
    dom, dx = scene.domain, scene.spacing
    if inlet.diameter < dx:
        raise ctx.problem("inlet.diameter", f"{inlet.diameter!r} is narrower than the spacing "
                                            f"{dx!r}: expected a diameter >= spacing")
    for d in range(scene.dimension):
        if not dom.lower[d] <= inlet.centre[d] <= dom.upper[d]:
            raise ctx.problem("inlet.centre", f"{list(inlet.centre)} lies outside the domain "
                                              f"{list(dom.lower)} .. {list(dom.upper)}")
    if inlet.close_level is not None:
        if not scene.walls or scene.gravity is None:
            raise ctx.problem("inlet.close_level", "a fill level needs a [[wall]] box (the "
                                                   "vessel) and [gravity] (which way is up)")
        if inlet.close_time is None and inlet.close_level > _vessel_height(scene):
            raise ctx.problem("inlet.close_level", f"{inlet.close_level!r} is above the top "
                                                   "of the vessel (the first [[wall]] box)")


def _vessel_height(scene: Scene) -> float:
    """Inner height of the first wall box along gravity (the vessel the inlet fills)."""
    axis = max(range(scene.dimension), key=lambda d: abs(scene.gravity[d]))
    return scene.walls[0].upper[axis] - scene.walls[0].lower[axis]


def _check_tracers(scene: Scene, ctx: Context) -> None:
    """Tracers seeded before the run ends: ``tracers.start < end_time``."""
    tracers = scene.tracers
    if tracers is None:
        return
    if tracers.start >= scene.end_time:
        raise ctx.problem("tracers.start", f"{tracers.start!r} is not before end_time "
                                           f"{scene.end_time!r}")


def _check_box(key: str, box: Domain | Block | Wall, ctx: Context) -> None:
    """``lower < upper`` along every axis."""
    for d, (lo, hi) in enumerate(zip(box.lower, box.upper)):
        if not lo < hi:
            raise ctx.problem(
                f"{key}.upper",
                f"upper[{d}] = {hi!r} is not above {key}.lower[{d}] = {lo!r}: "
                f"expected lower < upper along {AXES[d]}",
            )


def _check_blocks(scene: Scene, ctx: Context) -> None:
    """Blocks inside the domain, not empty, not overlapping, with initial fields that the
    scene can support."""
    tol = TOL * scene.spacing
    for i, b in enumerate(scene.blocks):
        key = f"block.{i}"
        _check_box(key, b, ctx)
        _check_block_extent(scene, key, b, ctx)
        for j in range(i):
            if _overlap(b.lower, b.upper, scene.blocks[j].lower, scene.blocks[j].upper, tol):
                raise ctx.problem(key, f"overlaps block.{j}: expected blocks that do not overlap")
        _check_block_fields(scene, key, b, ctx)


def _check_block_extent(scene: Scene, key: str, b: Block, ctx: Context) -> None:
    """Inside the domain along every axis, and at least one lattice site wide."""
    dx, dom = scene.spacing, scene.domain
    tol = TOL * dx
    for d, ax in enumerate(AXES[: scene.dimension]):
        for end, value, outside in (
            ("lower", b.lower[d], b.lower[d] < dom.lower[d] - tol),
            ("upper", b.upper[d], b.upper[d] > dom.upper[d] + tol),
        ):
            if outside:
                raise ctx.problem(
                    f"{key}.{end}",
                    f"{end}[{d}] = {value!r} lies outside the domain "
                    f"[{dom.lower[d]!r}, {dom.upper[d]!r}] along {ax}: expected the block "
                    "inside domain.lower/upper",
                )
        if lattice_count(b.upper[d] - b.lower[d], dx) < 1:
            raise ctx.problem(
                key,
                f"extent {b.upper[d] - b.lower[d]!r} along {ax} holds no particle at "
                f"spacing {dx!r}: expected an extent >= spacing",
            )


def _check_block_fields(scene: Scene, key: str, b: Block, ctx: Context) -> None:
    """Initial velocity and pressure fields the scene supports: a hydrostatic pressure needs
    gravity, the Taylor-Green pressure its velocity and a large enough c_s."""
    if b.pressure == "hydrostatic" and (scene.gravity is None or not any(scene.gravity)):
        raise ctx.problem(
            f"{key}.pressure",
            "'hydrostatic' needs gravity: expected a [gravity] table with g != 0 "
            "(or pressure = 'zero')",
        )
    if b.pressure == "hydrostatic" and scene.numerics.gravity_ramp_time > 0.0:
        raise ctx.problem(
            f"{key}.pressure",
            "'hydrostatic' is the pressure under full gravity, but numerics.gravity_ramp_time "
            f"= {scene.numerics.gravity_ramp_time!r} starts the run without it: expected "
            "pressure = 'zero' (or gravity_ramp_time = 0)",
        )
    if b.pressure != "taylor_green":
        return
    if b.velocity_field != "taylor_green":
        raise ctx.problem(
            f"{key}.pressure",
            "'taylor_green' pressure belongs to the Taylor-Green velocity field: "
            "expected velocity_field = 'taylor_green'",
        )
    # The inverse Tait equation needs 1 + gamma p_min / (rho0 c_s^2) > 0 with the
    # Taylor-Green minimum p_min = -f rho0 U^2: f = 1/2 in 2D, 3/8 in 3D (geometry.py).
    fl = scene.fluid
    f = 0.375 if scene.dimension == 3 else 0.5
    if 1.0 - fl.gamma * f * b.amplitude**2 / fl.c_s**2 <= 0.0:
        raise ctx.problem(
            "fluid.c_s",
            f"c_s = {fl.c_s!r} is too small for the Taylor-Green pressure of "
            f"{key} (amplitude {b.amplitude!r}): expected c_s > "
            f"{math.sqrt(fl.gamma * f) * abs(b.amplitude):.4g}",
        )


def _check_walls(scene: Scene, ctx: Context) -> None:
    """Walls not narrower than a spacing, with no face on a periodic axis, their layers
    inside the domain, and no block reaching into their layers."""
    dx, dom = scene.spacing, scene.domain
    tol = TOL * dx
    for i, w in enumerate(scene.walls):
        key = f"wall.{i}"
        _check_box(key, w, ctx)
        lo, hi = _wall_extent(w, dx)
        for d, ax in enumerate(AXES[: scene.dimension]):
            if lattice_count(w.upper[d] - w.lower[d], dx) < 1:
                raise ctx.problem(
                    key,
                    f"inner extent {w.upper[d] - w.lower[d]!r} along {ax} is narrower than "
                    f"the spacing {dx!r}: expected an extent >= spacing",
                )
            for face, outer, outside in (
                (f"-{ax}", lo[d], lo[d] < dom.lower[d] - tol),
                (f"+{ax}", hi[d], hi[d] > dom.upper[d] + tol),
            ):
                if face not in w.faces:
                    continue
                if dom.periodic[d]:
                    raise ctx.problem(
                        f"{key}.faces",
                        f"face '{face}' lies on an axis that domain.periodic makes periodic: "
                        f"expected no wall face along {ax}",
                    )
                if outside:
                    raise ctx.problem(
                        key,
                        f"its {w.layers} layers behind face '{face}' reach {ax} = {outer:.6g} "
                        f"at spacing {dx!r}, outside the domain [{dom.lower[d]!r}, "
                        f"{dom.upper[d]!r}]: expected the wall layers inside the domain "
                        "(enlarge domain.lower/upper or use fewer layers)",
                    )
        for j, b in enumerate(scene.blocks):
            # The fluid must stay on the inner side of every listed face; a block that
            # reaches into the layers would put fluid particles inside the wall.
            for face in w.faces:
                d = AXES.index(face[1])
                slab_lo, slab_hi = list(lo), list(hi)
                if face[0] == "-":
                    slab_hi[d] = w.lower[d]
                else:
                    slab_lo[d] = w.upper[d]
                if _overlap(b.lower, b.upper, slab_lo, slab_hi, tol):
                    raise ctx.problem(
                        f"block.{j}",
                        f"reaches into the layers of {key} behind face '{face}': expected "
                        f"the fluid on the inner side of the wall ({key}.lower/upper)",
                    )


def _check_moving_walls(scene: Scene, ctx: Context) -> None:
    """A wall's moving faces among its faces, its velocity tangential to each of them."""
    for i, w in enumerate(scene.walls):
        key = f"wall.{i}"
        if w.moving is None:
            if any(w.velocity):
                raise ctx.problem(f"{key}.velocity",
                                  f"{list(w.velocity)} moves no particle: expected "
                                  f"{key}.moving, the faces that carry it")
            continue
        for face in w.moving:
            if face not in w.faces:
                raise ctx.problem(f"{key}.moving", f"face '{face}' is not a face of {key}: "
                                                   f"expected faces out of {list(w.faces)}")
            normal = w.velocity[AXES.index(face[1])]
            if normal != 0.0:
                raise ctx.problem(
                    f"{key}.velocity",
                    f"{list(w.velocity)} has the component {normal!r} across face '{face}': "
                    "expected a velocity tangential to the moving faces (walls stay in place)")


def _check_periodic(scene: Scene, ctx: Context) -> None:
    """Periodic axes long enough for the cell list, and closed by the blocks' lattices."""
    dx, dom = scene.spacing, scene.domain
    tol = TOL * dx
    for d, ax in enumerate(AXES[: scene.dimension]):
        if not dom.periodic[d]:
            continue
        length = dom.upper[d] - dom.lower[d]
        # The cell list needs at least three cells of the neighbour-list radius (the
        # support 2h plus the Verlet skin) along a periodic axis, or a particle would meet
        # the same neighbour twice (through both images).
        need = 3 * (SUPPORT + VERLET_SKIN) * scene.smoothing_length
        if length < need:
            raise ctx.problem(
                "domain.periodic",
                f"periodic axis {ax} has length {length:.6g} < 3 x (kernel support 2h + "
                f"skin {VERLET_SKIN:g}h) = {need:.6g}: expected a longer domain or a smaller "
                f"spacing",
            )
        # A block that fills the periodic axis must meet itself across the seam one spacing
        # apart, as everywhere else: the spacing must divide the length.
        n = length / dx
        for i, b in enumerate(scene.blocks):
            spans = abs(b.lower[d] - dom.lower[d]) <= tol and abs(b.upper[d] - dom.upper[d]) <= tol
            if spans and abs(n - round(n)) > TOL * max(1.0, n):
                raise ctx.problem(
                    "spacing",
                    f"{dx!r} does not divide the periodic length {length:.6g} along {ax} "
                    f"that block.{i} fills ({n:.6g} spacings): expected spacing = "
                    f"{length:.6g}/n so that the lattice closes across the periodic seam",
                )


def _overlap(lo1, hi1, lo2, hi2, tol) -> bool:
    """Whether two boxes share a volume (touching faces do not count)."""
    return all(min(h1, h2) - max(l1, l2) > tol for l1, h1, l2, h2 in zip(lo1, hi1, lo2, hi2))


def _wall_extent(wall: Wall, spacing: float) -> tuple[list[float], list[float]]:
    """The box covered by a wall's particles: the inner box grown by ``layers * spacing``
    across each listed face."""
    thick = wall.layers * spacing
    lo, hi = list(wall.lower), list(wall.upper)
    for d, ax in enumerate(AXES[: len(lo)]):
        if f"-{ax}" in wall.faces:
            lo[d] -= thick
        if f"+{ax}" in wall.faces:
            hi[d] += thick
    return lo, hi

