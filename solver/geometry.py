"""Particles from a scene: fluid lattices for the blocks and layered box walls.

Every particle sits at the centre of a lattice cell of side ``dx`` (the scene's spacing):

* a fluid block ``[lower, upper]`` holds the sites ``lower + (i + 0.5) dx``;
* a wall's layer ``k = 0 .. layers-1`` behind an inner face lies at
  ``face - (k + 0.5) dx`` (outward), so that the first wall layer is ``dx/2`` outside the
  face and the first fluid layer ``dx/2`` inside it: across a face, fluid and wall continue
  one lattice of spacing ``dx``.

The result is a :class:`ParticleSet`: fluid first, then boundary, ``id = arange(N)``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from solver.core.kernels import lattice_volume
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_NAMES
from solver.scene import Block, Scene, Wall, lattice_count

__all__ = ["ParticleSet", "build_particles", "density_from_pressure"]

_AXES = "xyz"


@dataclass(frozen=True, eq=False)
class ParticleSet:
    """The initial particles of a scene (float64, fluid first then boundary).

    Attributes
    ----------
    position, velocity : ndarray, shape (N, dim)
        [m] and [m/s].
    mass : ndarray, shape (N,)
        [kg] (per unit length in 2D: ``rho dx^2``).
    kind : ndarray of int8, shape (N,)
        ``solver.core.schema.KIND_*``.
    id : ndarray of int64, shape (N,)
        ``arange(N)``.
    """

    position: np.ndarray
    velocity: np.ndarray
    mass: np.ndarray
    kind: np.ndarray
    id: np.ndarray

    def __len__(self) -> int:
        return len(self.id)

    @property
    def dimension(self) -> int:
        return self.position.shape[1]

    def counts(self) -> dict[str, int]:
        """Number of particles of each kind, by name (every kind listed, zeros included)."""
        return {name: int(np.count_nonzero(self.kind == k)) for k, name in enumerate(KIND_NAMES)}


def density_from_pressure(pressure, rho0: float, c_s: float, gamma: float) -> np.ndarray:
    """Invert the Tait equation of state (eq. 25; docs/method.md §1).

    ``p = c_s^2 rho0 / gamma ((rho/rho0)^gamma - 1)``  gives
    ``rho = rho0 (1 + gamma p / (c_s^2 rho0))^(1/gamma)``.

    ``pressure`` is measured from the background pressure (``p - p_background``): the
    scene's initial pressure fields are the flow's own pressure, and the background only
    shifts the EOS. Raises ValueError where no density gives the pressure.
    """
    base = 1.0 + gamma * np.asarray(pressure, dtype=np.float64) / (c_s**2 * rho0)
    if np.any(base <= 0.0):
        raise ValueError(
            f"pressure down to {np.min(pressure):.6g} Pa is below the Tait minimum "
            f"{-(c_s**2) * rho0 / gamma:.6g} Pa: expected a larger c_s"
        )
    return rho0 * base ** (1.0 / gamma)


def _lattice(lower: float, upper: float, dx: float) -> np.ndarray:
    """Cell centres ``lower + (i + 0.5) dx`` inside ``[lower, upper]``."""
    return lower + (np.arange(lattice_count(upper - lower, dx)) + 0.5) * dx


def _grid(axes: list[np.ndarray]) -> np.ndarray:
    """All combinations of per-axis coordinates, shape (n, dim), x varying slowest."""
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _block_velocity(block: Block, position: np.ndarray, scene: Scene) -> np.ndarray:
    """Initial velocity: the block's uniform ``velocity``, plus a velocity field.

    ``"taylor_green"`` is the Taylor-Green vortex with ``L = domain.upper[0] -
    domain.lower[0]``, ``k = 2 pi / L`` and ``x, y, z`` measured from ``domain.lower``.
    In 2D, the decaying vortex array::

        u = -U cos(k x) sin(k y)
        v =  U sin(k x) cos(k y)

    In 3D, the vortex of Brachet et al. (1983, J. Fluid Mech. 130, 411-452), the initial
    field of the 3D Taylor-Green case at Re = 1600 (docs/validation.md, "3D Taylor-Green
    vortex, Re = 1600")::

        u =  U sin(k x) cos(k y) cos(k z)
        v = -U cos(k x) sin(k y) cos(k z)
        w = 0

    ``U = block.amplitude``; a non-zero ``velocity`` adds a uniform (Galilean) drift.
    """
    velocity = np.broadcast_to(np.asarray(block.velocity), position.shape).copy()
    if block.velocity_field == "taylor_green":
        k, rel = _taylor_green_frame(scene, position)
        u = block.amplitude
        if scene.dimension == 3:
            cz = np.cos(k * rel[:, 2])
            velocity[:, 0] += u * np.sin(k * rel[:, 0]) * np.cos(k * rel[:, 1]) * cz
            velocity[:, 1] += -u * np.cos(k * rel[:, 0]) * np.sin(k * rel[:, 1]) * cz
        else:
            velocity[:, 0] += -u * np.cos(k * rel[:, 0]) * np.sin(k * rel[:, 1])
            velocity[:, 1] += u * np.sin(k * rel[:, 0]) * np.cos(k * rel[:, 1])
    return velocity


def _taylor_green_frame(scene: Scene, position: np.ndarray) -> tuple[float, np.ndarray]:
    """Wave number 2 pi / L and positions relative to the domain's lower corner."""
    dom = scene.domain
    length = dom.upper[0] - dom.lower[0]
    return 2.0 * math.pi / length, position - np.asarray(dom.lower)


def _block_pressure(block: Block, position: np.ndarray, scene: Scene) -> np.ndarray:
    """Initial pressure (above the background) of the block's ``pressure`` field.

    ``"hydrostatic"``: ``p = rho0 |g| (top - z)``, with ``z = -x . g/|g|`` the height against
    gravity and ``top`` the block's highest point (its upper face for axis-aligned g).
    ``"taylor_green"``: the pressure of the Taylor-Green field of :func:`_block_velocity`
    (``k = 2 pi / L``), in 2D ``p = -rho0 U^2 / 4 (cos(2 k x) + cos(2 k y))`` and in 3D
    ``p = rho0 U^2 / 16 (cos(2 k x) + cos(2 k y)) (cos(2 k z) + 2)`` (Brachet et al. 1983).
    """
    rho0 = scene.fluid.rho0
    if block.pressure == "hydrostatic":
        g = np.asarray(scene.gravity, dtype=np.float64)
        g_abs = float(np.linalg.norm(g))
        down = g / g_abs
        height = -(position @ down)
        top = max(
            -(np.asarray(c) @ down) for c in itertools.product(*zip(block.lower, block.upper))
        )
        return rho0 * g_abs * (top - height)
    if block.pressure == "taylor_green":
        k, rel = _taylor_green_frame(scene, position)
        u = block.amplitude
        planar = np.cos(2 * k * rel[:, 0]) + np.cos(2 * k * rel[:, 1])
        if scene.dimension == 3:
            return rho0 * u**2 / 16.0 * planar * (np.cos(2 * k * rel[:, 2]) + 2.0)
        return -0.25 * rho0 * u**2 * planar
    return np.zeros(len(position))


def _wall_positions(wall: Wall, dx: float) -> np.ndarray:
    """Wall particles behind the listed faces of a box, corners and edges included.

    Along each axis the coordinates are the inner lattice plus ``layers`` sites beyond each
    listed face. A site of this extended lattice is a wall particle when it lies outside the
    inner box along at least one axis; as sites beyond a face exist only for listed faces,
    it is then outside only across listed faces (an open top stays open, and the side walls
    stop at the inner box's top). The lattice is anchored at ``wall.lower``; where the
    spacing does not divide the box, its far faces move in to the lattice (by less than one
    spacing), so walls are continuous and meet the fluid lattice of a block anchored there.
    """
    axes, outside = [], []
    for d, ax in enumerate(_AXES[: len(wall.lower)]):
        layers = (np.arange(wall.layers) + 0.5) * dx
        inner = _lattice(wall.lower[d], wall.upper[d], dx)
        parts = [inner]
        flags = [np.zeros(len(inner), dtype=bool)]
        if f"-{ax}" in wall.faces:
            parts.insert(0, wall.lower[d] - layers[::-1])
            flags.insert(0, np.ones(wall.layers, dtype=bool))
        if f"+{ax}" in wall.faces:
            # The far face is snapped to the lattice: when the spacing does not divide the
            # box, the wall continues the lattice right after the last inner site, rather
            # than at wall.upper, which would leave a hole in the perpendicular walls and a
            # gap of up to one spacing that the fluid would fall into.
            far = wall.lower[d] + len(inner) * dx
            parts.append(far + layers)
            flags.append(np.ones(wall.layers, dtype=bool))
        axes.append(np.concatenate(parts))
        outside.append(np.concatenate(flags))
    keep = _grid(outside).astype(bool).any(axis=1)
    return _grid(axes)[keep]


def _wall_velocity(wall: Wall, position: np.ndarray, dx: float) -> np.ndarray:
    """The velocity of a wall's particles: ``wall.velocity`` beyond a face of
    ``wall.moving`` (its whole layers, the corners it shares with other faces included, so
    that a lid spans the side walls' tops), zero elsewhere. The far face is the one
    :func:`_wall_positions` snapped to the lattice."""
    velocity = np.zeros_like(position)
    for face in wall.moving or ():
        d = _AXES.index(face[1])
        if face[0] == "-":
            beyond = position[:, d] < wall.lower[d]
        else:
            far = wall.lower[d] + lattice_count(wall.upper[d] - wall.lower[d], dx) * dx
            beyond = position[:, d] > far
        velocity[beyond] = wall.velocity
    return velocity


def _unique_rows(position: np.ndarray, dx: float) -> np.ndarray:
    """The indices of the particles that do not coincide (to 1e-3 dx) with an earlier one,
    in order: two walls that share a corner or overlap must not stack particles."""
    if len(position) == 0:
        return np.arange(0)
    keys = np.rint(position / (1e-3 * dx)).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def build_particles(scene: Scene) -> ParticleSet:
    """Fluid and wall particles of a validated scene.

    Parameters
    ----------
    scene : Scene
        From :func:`solver.scene.load_scene` (its validation guarantees blocks inside the
        domain and clear of the walls, and no walls along periodic axes).

    Returns
    -------
    ParticleSet
        Fluid (block by block, in scene order) then boundary particles, float64.
        Fluid mass is ``rho_initial V`` with ``rho_initial`` the inverse Tait density
        (:func:`density_from_pressure`) of the block's initial pressure; wall mass is
        ``rho0 V`` and wall velocity zero, or ``wall.velocity`` behind its ``moving``
        faces (:func:`_wall_velocity`; the stepper keeps every wall particle's position
        and velocity). ``V`` is the lattice volume of
        :func:`solver.core.kernels.lattice_volume` (about ``dx^dim``), so that summation
        density gives exactly ``rho_initial`` on the initial lattice.
    """
    dim, dx = scene.dimension, scene.spacing
    fluid = scene.fluid
    cell = lattice_volume(scene.kernel, scene.smoothing_length, dx, dim)

    positions, velocities, masses = [], [], []
    for block in scene.blocks:
        pos = _grid([_lattice(block.lower[d], block.upper[d], dx) for d in range(dim)])
        rho = density_from_pressure(
            _block_pressure(block, pos, scene), fluid.rho0, fluid.c_s, fluid.gamma
        )
        positions.append(pos)
        velocities.append(_block_velocity(block, pos, scene))
        masses.append(rho * cell)
    n_fluid = sum(len(p) for p in positions)

    walls = [_wall_positions(w, dx) for w in scene.walls]
    wall_pos = np.concatenate(walls) if walls else np.empty((0, dim))
    wall_vel = np.concatenate([_wall_velocity(w, p, dx) for w, p in zip(scene.walls, walls)]
                              or [np.empty((0, dim))])
    first = _unique_rows(wall_pos, dx)
    wall_pos = wall_pos[first]
    positions.append(wall_pos)
    velocities.append(wall_vel[first])
    masses.append(np.full(len(wall_pos), fluid.rho0 * cell))

    n = n_fluid + len(wall_pos)
    kind = np.full(n, KIND_BOUNDARY, dtype=np.int8)
    kind[:n_fluid] = KIND_FLUID
    return ParticleSet(
        position=np.ascontiguousarray(np.concatenate(positions), dtype=np.float64),
        velocity=np.ascontiguousarray(np.concatenate(velocities), dtype=np.float64),
        mass=np.concatenate(masses).astype(np.float64),
        kind=kind,
        id=np.arange(n, dtype=np.int64),
    )
