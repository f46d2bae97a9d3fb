"""A run's set-up besides the stepper: the particle table the history holds, the
stages the scene declares (:func:`run_stages`) and numba's threads."""

from __future__ import annotations

import numpy as np

from .core.schema import KIND_FLUID, NO_PARENT
from .inlet import Inlet, InletStage
from .tracers import TracerSeeding


class ParticleTable:
    """Every particle the history holds: ids 0..n-1, their masses, kinds and parents.

    The scene's particles come first (as built), then an inlet's, then tracers; particles
    born during the run are in the table, and so in the file, from the first frame on.
    """

    def __init__(self, particles):
        if not np.array_equal(particles.id, np.arange(particles.id.size)):
            raise ValueError("particle ids must be 0 .. n-1 in build order")
        self.mass = np.asarray(particles.mass, dtype=np.float64)
        self.kind = np.asarray(particles.kind, dtype=np.int8)
        self.parent = np.full(self.kind.size, NO_PARENT, dtype=np.int64)
        self.has_parent = False

    @property
    def size(self) -> int:
        return self.kind.size

    def extend(self, ids, mass, kind, parent=None):
        ids = np.asarray(ids)
        if not np.array_equal(ids, self.size + np.arange(ids.size)):
            raise ValueError("new particle ids must continue the table")
        self.mass = np.concatenate([self.mass, np.broadcast_to(mass, ids.shape)])
        self.kind = np.concatenate([self.kind, np.full(ids.size, kind, dtype=np.int8)])
        parent = NO_PARENT if parent is None else parent
        self.parent = np.concatenate([self.parent, np.broadcast_to(parent, ids.shape)])


def run_stages(scene, particles, table) -> list:
    """The stages of a run besides the step, from what the scene declares, in this order:
    the inlet (:class:`~solver.inlet.InletStage`) and tracer seeding
    (:class:`~solver.tracers.TracerSeeding`). None for a scene without them.

    A stage has ``stop_times`` (times the steps land on), ``provisional_output`` (the
    history's particle count is not known at the start), ``prepare(stepper, table)``
    (before the first evaluation), ``at_stop(t, stepper, output)`` (at t = 0 before the
    first frame and at every stop, before its frame), ``after_step(stepper)`` and
    ``report(output)`` (its part of the summary's message; "" for none).
    """
    stages = []
    if scene.inlet is not None:
        fluid_mass = float(np.sum(particles.mass[particles.kind == KIND_FLUID]))
        stages.append(InletStage(Inlet(scene, first_id=table.size,
                                       initial_fluid_mass=fluid_mass)))
    if scene.tracers is not None:
        stages.append(TracerSeeding(scene))
    return stages


def provisional_output(stages, resumed_at) -> bool:
    """Whether the history starts provisional: tracers seeded later, not yet seeded."""
    return any(stage.provisional_output and (resumed_at is None or resumed_at < stage.start)
               for stage in stages)


def set_threads(threads) -> int:
    """Set numba's thread count (None: keep numba's, i.e. all cores); return it."""
    import numba

    if threads is not None:
        numba.set_num_threads(int(threads))
    return numba.get_num_threads()
