"""An inlet: a nozzle that injects fluid particles layer by layer, then closes.

The scene's ``[inlet]`` declares a circular nozzle (3D) or a slot (2D): its exit plane
through ``centre`` normal to the jet ``direction``, its ``diameter`` and the jet ``speed``
(:class:`solver.scene.Inlet`). The paper leaves the inlet open (docs/method.md §6); this
one is a moving buffer, as inlet buffer zones are in DualSPHysics and PySPH:

- The nozzle holds ``buffer_layers`` layers of particles upstream of the exit plane, a lattice
  of spacing ``dx`` clipped to the disc (or slot). They move rigidly at the jet velocity
  (kind :data:`~solver.core.schema.KIND_INLET`): the fluid sees them as neighbours, so the
  jet leaves the nozzle with a full kernel support behind it, but no force acts on them.
  ``buffer_layers`` covers the kernel support, ``ceil(2 h / dx)``.
- A particle that crosses the exit plane becomes free fluid.
- A new layer enters at the back of the buffer when the last one has moved one spacing:
  layer ``k`` is born once ``speed t >= (k - L + 1) dx`` (``L`` buffer layers), at the lattice
  position ``s = speed t - (k + 0.5) dx`` along the jet (``s`` < 0 inside the nozzle). The
  buffer moves at exactly ``speed``, so the layers keep their spacing and the mass flux is
  ``n_layer m speed / dx``, independent of the time step.
- It closes when the fluid would stand ``close_level`` high at rest in the vessel (the first
  ``[[wall]]`` box: initial fluid mass plus injected mass over ``rho0`` and the floor area)
  or at ``close_time``, or stays open to the end of the run. On closing, the particles still
  in the nozzle are released as free fluid: no particle is removed, so the history never
  loses one.

Because the schedule is set by ``speed`` and ``dx`` alone, the number of particles an inlet
will ever inject is known before the run (:attr:`Inlet.capacity`): the history holds them
all from the first frame, with fill values until each is born (data_schema.md).
"""

from __future__ import annotations

import math

import numpy as np

from .core.kernels import lattice_volume
from .core.schema import KIND_FLUID, KIND_INLET
from .geometry import build_particles

#: Relative tolerance on the layer schedule (``speed t`` against multiples of ``dx``).
_SCHEDULE_TOL = 1e-9


def _plane_basis(direction: np.ndarray) -> np.ndarray:
    """Unit vectors spanning the plane normal to ``direction`` (one in 2D, two in 3D)."""
    dim = direction.size
    if dim == 2:
        return np.array([[-direction[1], direction[0]]])
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    e1 = np.cross(direction, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(direction, e1)
    return np.array([e1, e2])


def layer_offsets(diameter: float, spacing: float, direction) -> np.ndarray:
    """The particles of one layer, as offsets from the nozzle centre in the exit plane.

    A square lattice of ``spacing`` centred on the axis: ``n = max(1, round(D / dx))`` sites
    across, clipped to the disc of diameter ``D`` in 3D (all ``n`` sites of the slot in 2D).
    """
    direction = np.asarray(direction, dtype=np.float64)
    basis = _plane_basis(direction)
    n = max(1, round(diameter / spacing))
    c = (np.arange(n) - 0.5 * (n - 1)) * spacing
    if direction.size == 2:
        coords = c[:, None]
    else:
        a, b = np.meshgrid(c, c, indexing="ij")
        coords = np.column_stack([a.ravel(), b.ravel()])
        inside = np.sum(coords**2, axis=1) <= (0.5 * diameter) ** 2 * (1 + 1e-9)
        if not inside.any():  # a nozzle one spacing wide: keep the centre
            inside = np.sum(coords**2, axis=1) == np.min(np.sum(coords**2, axis=1))
        coords = coords[inside]
    return coords @ basis


class Inlet:
    """The injection schedule and state of one scene's inlet.

    Parameters
    ----------
    scene : solver.scene.Scene
        With ``scene.inlet`` set.
    first_id : int
        Id of the first particle this inlet injects; its particles take the ids
        ``first_id .. first_id + capacity - 1`` in birth order.
    initial_fluid_mass : float
        Mass of the fluid in the scene at t = 0 (for the fill level).

    Attributes
    ----------
    capacity : int
        Particles the inlet injects in the whole run.
    per_layer : int
        Particles in one layer.
    buffer_layers : int
        Layers inside the nozzle.
    particle_mass : float
        ``rho0 V``, V the lattice volume of the solver (so summation density gives rho0).
    is_open : bool
        False once the inlet has closed.
    closed_at : float or None
        The time it closed.
    """

    def __init__(self, scene, first_id: int, initial_fluid_mass: float):
        spec = scene.inlet
        dim, dx = scene.dimension, scene.spacing
        self.spec = spec
        self.spacing = dx
        self.centre = np.asarray(spec.centre, dtype=np.float64)
        self.direction = np.asarray(spec.direction, dtype=np.float64)
        self.offsets = layer_offsets(spec.diameter, dx, self.direction)
        self.per_layer = len(self.offsets)
        h = scene.smoothing_length
        self.buffer_layers = max(1, math.ceil(2.0 * h / dx - 1e-9))
        self.particle_mass = scene.fluid.rho0 * lattice_volume(scene.kernel, h, dx, dim)
        self.first_id = int(first_id)
        self.layers = self._layers_needed(scene, initial_fluid_mass)
        self.capacity = self.layers * self.per_layer
        self.created = 0
        self.is_open = True
        self.closed_at = None

    # ---- schedule ----------------------------------------------------------------------------
    def _layers_needed(self, scene, initial_fluid_mass: float) -> int:
        spec, dx, L = self.spec, self.spacing, self.buffer_layers
        if spec.close_level is None:
            # Open until close_time, or to the end of the run (a later close_time is the same).
            until = min(spec.close_time or math.inf, scene.end_time)
            return L + math.floor(spec.speed * until / dx + _SCHEDULE_TOL)
        # Fill level: the mass that makes the vessel's water stand close_level high at rest.
        wall = scene.walls[0]
        axis = max(range(scene.dimension), key=lambda d: abs(scene.gravity[d]))
        area = math.prod(wall.upper[d] - wall.lower[d]
                         for d in range(scene.dimension) if d != axis)
        missing = spec.close_level * area * scene.fluid.rho0 - initial_fluid_mass
        particles = max(0, math.ceil(missing / self.particle_mass - _SCHEDULE_TOL))
        return max(L, math.ceil(particles / self.per_layer))

    @property
    def closing_time(self) -> float:
        """When the inlet closes [s]: ``close_time``, or for a fill level the time its last
        layer enters, ``(layers - L) dx / speed`` (the schedule does not depend on the
        flow); None for an inlet open to the end. The run closes it at the end of the
        first step at or after this time."""
        if self.spec.close_level is None:
            return self.spec.close_time  # None: open to the end
        return (self.layers - self.buffer_layers) * self.spacing / self.spec.speed

    @property
    def mass_flux(self) -> float:
        """Injected mass per second while open [kg/s; kg/(m s) in 2D]."""
        return self.per_layer * self.particle_mass * self.spec.speed / self.spacing

    def _layer(self, k: int, t: float):
        """Ids, positions, velocities, masses and kinds of layer ``k`` at time ``t``."""
        s = self.spec.speed * t - (k + 0.5) * self.spacing
        ids = self.first_id + k * self.per_layer + np.arange(self.per_layer, dtype=np.int64)
        position = self.centre + self.offsets + s * self.direction
        velocity = np.broadcast_to(self.spec.speed * self.direction, position.shape).copy()
        mass = np.full(self.per_layer, self.particle_mass)
        kind = np.full(self.per_layer, KIND_INLET, dtype=np.int8)
        return ids, position, velocity, mass, kind

    def _due(self, t: float) -> bool:
        k = self.created
        return (k < self.layers and self.spec.speed * t
                >= (k - self.buffer_layers + 1) * self.spacing * (1 - _SCHEDULE_TOL))

    # ---- the run ------------------------------------------------------------------------------
    def start(self, stepper) -> None:
        """Fill the nozzle at t = 0 (before the stepper's first evaluation)."""
        layers = [self._layer(k, 0.0) for k in range(min(self.buffer_layers, self.layers))]
        self.created = len(layers)
        stepper.add_particles(*(np.concatenate(parts) for parts in zip(*layers)))
        if self.created == self.layers and self.spec.close_level is not None:
            self._close(stepper, 0.0)

    def update(self, stepper) -> None:
        """After a step: release what crossed the exit, add the layers due, maybe close."""
        if not self.is_open:
            return
        t = stepper.time
        rows, position = stepper.rows_of_kind(KIND_INLET)
        crossed = (position - self.centre) @ self.direction >= 0.0
        if crossed.any():
            stepper.set_kind(rows[crossed], KIND_FLUID)
        new = []
        while self._due(t):
            new.append(self._layer(self.created, t))
            self.created += 1
        if new:
            stepper.add_particles(*(np.concatenate(parts) for parts in zip(*new)))
        spec = self.spec
        if spec.close_time is not None:
            if t >= spec.close_time * (1 - _SCHEDULE_TOL):
                self._close(stepper, t)
        elif spec.close_level is not None and self.created == self.layers:
            self._close(stepper, t)

    def _close(self, stepper, t: float) -> None:
        rows, _ = stepper.rows_of_kind(KIND_INLET)
        if rows.size:
            stepper.set_kind(rows, KIND_FLUID)
        self.is_open = False
        self.closed_at = t

    def describe(self) -> str:
        spec = self.spec
        close = (f"level {spec.close_level:g} m" if spec.close_level is not None
                 else f"t = {spec.close_time:g} s" if spec.close_time is not None
                 else "the end of the run")
        return (f"inlet: {self.per_layer} particles per layer, {self.layers} layers "
                f"({self.capacity} particles), {spec.speed:g} m/s, closes at {close}")


def inlet_close_time(scene) -> float | None:
    """When a scene's inlet closes [s], known before the run (docs/method.md §6).

    The paper's Test Case I (section III-C) analyses the frames right after the jet that
    fills its vessel stops; the schedule depends on the scene alone (``speed``, ``dx`` and
    the fluid the scene starts with), not on the flow, so the time is known without running.

    Parameters
    ----------
    scene : solver.Scene
        A loaded scene with an ``[inlet]`` (:func:`solver.load_scene`).

    Returns
    -------
    float or None
        The inlet's ``close_time``; for a ``close_level``, the time its last layer enters,
        ``(layers - L) dx / speed`` (:attr:`Inlet.closing_time`); None for an inlet open to
        the end of the run. The run closes it at the end of the first step at or after
        this time.

    Raises
    ------
    ValueError
        The scene has no ``[inlet]``.
    """
    if scene.inlet is None:
        raise ValueError(f"scene {scene.name!r} has no [inlet] table, so no inlet closing "
                         "time; expected a scene with an inlet")
    if scene.inlet.close_level is None:
        return scene.inlet.close_time  # no fill level: the particles are not needed
    # The fill level counts the fluid the scene starts with, as the run does.
    particles = build_particles(scene)
    fluid_mass = float(np.sum(particles.mass[particles.kind == KIND_FLUID]))
    return Inlet(scene, first_id=particles.id.size, initial_fluid_mass=fluid_mass).closing_time


class InletStage:
    """The inlet as a stage of the run loop (:func:`solver.runner.run`; docs/method.md §6).

    Before the first evaluation it reserves the inlet's particles in the history (all of
    them, born or not: the schedule fixes how many) and fills the nozzle; after every step
    it releases, injects and closes (:meth:`Inlet.update`); a ``close_time`` is a time the
    run's steps land on. At the end it says what it injected and when it closed.
    """

    provisional_output = False

    def __init__(self, inlet: Inlet):
        self.inlet = inlet

    @property
    def stop_times(self) -> tuple[float, ...]:
        close_time = self.inlet.spec.close_time
        return () if close_time is None else (close_time,)

    def prepare(self, stepper, table) -> None:
        inlet = self.inlet
        table.extend(inlet.first_id + np.arange(inlet.capacity),
                     np.full(inlet.capacity, inlet.particle_mass), KIND_FLUID)
        inlet.start(stepper)

    def at_stop(self, t: float, stepper, output) -> None:
        """Nothing: the inlet acts after every step."""

    def after_step(self, stepper) -> None:
        self.inlet.update(stepper)

    def report(self, output) -> str:
        inlet = self.inlet
        closed = (f"; closed at t = {inlet.closed_at:.6g} s" if inlet.closed_at is not None
                  else "; still open")
        return inlet.describe() + closed
