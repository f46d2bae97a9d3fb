"""Passive tracers: one child per marked fluid particle, moved by the flow, acting on nothing.

The scene's ``[tracers]`` declares a core (a point, or a particle id) and a radius
(:class:`solver.scene.Tracers`). At time ``start`` every fluid particle within ``radius`` of
the core is marked and gets one tracer child at its own position (docs/method.md §6).
From then on a tracer moves with the Shepard-normalised SPH interpolation of the fluid
velocity at its position (:func:`solver.backends.cpu.tracer_velocity_pass`), integrated by
the same predictor-corrector as the fluid (its midpoint rule for ``dx/dt = u(x, t)``).
Tracers are nobody's neighbours: they change neither the flow nor each other.

In the history, tracers have kind ``KIND_TRACER`` (2), mass 0 (they carry none) and
``parent`` = the marked particle's id; the other particles have ``parent`` = -1.

The paper picks its core particles from the Eulerian classification of a developed flow
(Test Cases II and III); ``flowstruct`` does that picking, and hands the chosen id to the
scene as ``tracers.core_particle`` (the solver never imports the analysis).
"""

from __future__ import annotations

import numpy as np

from .core.schema import KIND_FLUID, KIND_TRACER


def select_parents(scene, stepper):
    """Ids (ascending) of the fluid particles marked at ``tracers.start``, and the core.

    Raises ValueError naming the key when the core particle is not a fluid particle of the
    run or the marked region holds no fluid particle.
    """
    spec = scene.tracers
    rows, position = stepper.rows_of_kind(KIND_FLUID)
    ids = stepper.ids_of(rows)
    if spec.core_particle is not None:
        where = np.flatnonzero(ids == spec.core_particle)
        if where.size == 0:
            raise ValueError(
                f"tracers.core_particle = {spec.core_particle} is not a fluid particle at "
                f"t = {stepper.time:.6g} s (the scene's fluid ids are those of kind {KIND_FLUID} "
                "in its history)")
        core = position[where[0]].astype(np.float64)
    else:
        core = np.asarray(spec.core, dtype=np.float64)
    lower = np.asarray(scene.domain.lower, dtype=np.float64)
    upper = np.asarray(scene.domain.upper, dtype=np.float64)
    periodic = np.asarray(scene.domain.periodic, dtype=bool)
    d = position - core
    length = upper - lower
    d[:, periodic] -= length[periodic] * np.round(d[:, periodic] / length[periodic])
    marked = np.einsum("ij,ij->i", d, d) <= spec.radius**2
    if not marked.any():
        raise ValueError(
            f"tracers: no fluid particle within tracers.radius = {spec.radius:g} m of the core "
            f"({', '.join(f'{c:.4g}' for c in core)}) at t = {stepper.time:.6g} s")
    order = np.argsort(ids[marked])
    return ids[marked][order], position[marked][order], core


def seed(scene, stepper, first_id: int):
    """Mark the parents and add their tracer children to ``stepper``.

    Returns ``(tracer_ids, parent_ids)``; tracer ``first_id + k`` is the child of the k-th
    parent in ascending id order.
    """
    parents, position, _ = select_parents(scene, stepper)
    n = parents.size
    tracer_ids = first_id + np.arange(n, dtype=np.int64)
    stepper.add_particles(tracer_ids, position, np.zeros_like(position), np.zeros(n),
                          np.full(n, KIND_TRACER, dtype=np.int8))
    return tracer_ids, parents


class TracerSeeding:
    """Seeding the scene's tracers as a stage of the run loop (:func:`solver.runner.run`;
    docs/method.md §6).

    The history gets a ``parent`` variable; at ``tracers.start`` (a time the run's steps
    land on; at t = 0 before the first frame) the tracers are seeded and join the history.
    Seeded after t = 0, their number is unknown until then, so the history is provisional
    until they are (``solver.run_output.Output``); if the run ends first it says so.
    """

    def __init__(self, scene):
        self.scene = scene
        self.start = scene.tracers.start

    @property
    def stop_times(self) -> tuple[float, ...]:
        return (self.start,)

    @property
    def provisional_output(self) -> bool:
        return self.start > 0.0

    def prepare(self, stepper, table) -> None:
        table.has_parent = True

    def at_stop(self, t: float, stepper, output) -> None:
        if t == self.start:
            output.add_tracers(*seed(self.scene, stepper, output.table.size))

    def after_step(self, stepper) -> None:
        """Nothing: tracers move with the step itself (the integrator's tracer stage)."""

    def report(self, output) -> str:
        if not output.provisional:
            return ""
        return ("tracers were never seeded (the run ended before "
                f"tracers.start = {self.start:g} s)")
