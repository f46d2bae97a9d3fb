"""The history file of a run (:class:`Output`): frames written as the run goes, particles
born during it (an inlet's, tracers), a resumed history extended, and the file put in
place however the run ends (:class:`~solver.output_file.Destination`)."""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .core import layout, schema
from .core.history import HistoryWriter
from .core.netcdf_lock import NETCDF_LOCK
from .core.schema import ENERGY_VARIABLES, KIND_FLUID, KIND_TRACER, STATIC_KINDS
from .resume import state_attributes
from .run_energy import EnergyBudget


@dataclass(frozen=True)
class HistorySpec:
    """How a run's history file is made, besides its particles (:class:`Output`).

    ``dimension``, ``attrs`` (:func:`~solver.run_attributes.history_attributes`), ``title``
    and ``layout`` are those of a new file; ``provisional``: frames go to a provisional file
    until tracers are seeded; ``density_check(rho, stepper, frame)`` refuses a frame
    (SimulationError); ``resume_from``: the history a resumed run extends;
    ``state_attributes(stepper)``: the ``resume_*`` attributes written with every frame
    (:func:`solver.resume.state_attributes`); ``energy``: the fluid's energy budget written
    with every frame (:class:`~solver.run_energy.EnergyBudget`).
    """

    dimension: int
    attrs: dict
    title: str
    layout: str | None = None
    provisional: bool = False
    density_check: Callable | None = None
    resume_from: Path | None = None
    state_attributes: Callable = field(default=lambda stepper: state_attributes(stepper, ()))
    energy: EnergyBudget | None = None


class Output:
    """The history file of a run, including particles born during it.

    Frames go to the destination's temporary file (:class:`~solver.output_file.Destination`),
    published at ``out`` after each frame when ``out`` is new and put in place at the end.

    A particle that does not exist yet (an inlet's future layers) is stored as NaN in a
    frame (``exists`` of :meth:`HistoryWriter.write_frame`). Tracers seeded after t = 0
    are a different case: how many there will be is only known when they are seeded, and a
    netCDF file's particle dimension is fixed. Until then frames go to a provisional file
    (the temporary file's name + ``.part``); at seeding the history is created with every
    particle and those frames are copied in (tracers as NaN). If the run stops before, the
    provisional file becomes the history, valid and without tracers.

    Each frame is checked first (``density_check``): one that fails is not written.
    """

    def __init__(self, destination, table, spec: HistorySpec):
        self.destination = destination
        self.spec = spec
        self.layout = spec.layout  # of a new history; a resumed one keeps its own
        self.path = destination.partial
        self.table = table
        self.dimension = spec.dimension
        self.attrs = spec.attrs
        self.title = spec.title
        self.provisional = spec.provisional
        self.density_check = spec.density_check
        self.energy = spec.energy
        path = self.path.with_name(self.path.name + ".part") if self.provisional else self.path
        if spec.resume_from is None:
            self.writer = self._open(path)
        else:  # a copy of the history, extended (the original stays whole until the end)
            self.writer = self._reopen(spec.resume_from, path)

    def _reopen(self, history, path):
        """A copy of ``history`` at ``path`` to append to, its scene attributes the resumed
        run's; with room for more particles when the resumed run has more (an inlet open
        to a later end_time)."""
        shutil.copyfile(history, path)
        writer = HistoryWriter.reopen(path)
        if writer.n_particles < self.table.size:
            writer.close()
            smaller = path.with_name(path.name + ".grow")
            os.replace(path, smaller)
            writer = self._open(path)
            copy_frames(smaller, writer)
            os.remove(smaller)
        # The resumed scene's record: it differs from the file's in end_time and
        # numerics.max_steps at most (solver.resume), the rest is rewritten as it was.
        writer.set_attributes(self.attrs)
        if self.energy is not None:
            self._continue_energy(writer)
        return writer

    def _continue_energy(self, writer):
        """A resumed history's energy budget: the dissipated energy continues from the
        file's first frame. A history written without the budget gets it, computed for its
        frames from what they store (fluid positions, velocities and densities)."""
        writer.add_energy()
        first = writer.read_frame(0).energy
        if all(math.isfinite(first[name]) for name in ENERGY_VARIABLES[:3]):
            self.energy.reference = sum(first[name] for name in ENERGY_VARIABLES[:3])
            return
        mass, kind = writer.particles()
        for k in range(writer.frames_written):
            frame = writer.read_frame(k)
            rows = (kind == KIND_FLUID) & frame.exists
            writer.set_energy(k, self.energy.frame(mass[rows], frame.position[rows],
                                                   frame.velocity[rows], frame.density[rows]))

    def _open(self, path):
        t = self.table
        return HistoryWriter(path, particle_id=np.arange(t.size), mass=t.mass, kind=t.kind,
                             dimension=self.dimension, attrs=self.attrs, title=self.title,
                             parent=t.parent if t.has_parent else None,
                             layout=self.layout, static_kinds=STATIC_KINDS,
                             energy=self.energy is not None)

    @property
    def frames_written(self) -> int:
        return self.writer.frames_written

    def write(self, stepper, check: bool = True):
        """Write the stepper's state as a frame; with ``check``, refuse (SimulationError,
        nothing written) a state that fails the density check."""
        t0 = time.perf_counter()
        stepper.refresh_density()
        ids, x, v, rho, p = stepper.frame()
        fluid = stepper.kind[np.argsort(stepper.ids, kind="stable")] == KIND_FLUID
        if check and self.density_check is not None:
            self.density_check(rho[fluid], stepper, self.frames_written)
        energy = None
        if self.energy is not None:  # the fluid's masses are constant: the table's
            energy = self.energy.frame(self.table.mass[ids[fluid]], x[fluid], v[fluid],
                                       rho[fluid])
        n, dim = self.writer.n_particles, self.dimension
        if ids.size == n:
            exists = None
        else:
            exists = np.zeros(n, dtype=bool)
            exists[ids] = True
            x, v = scatter(ids, x, (n, dim)), scatter(ids, v, (n, dim))
            rho, p = scatter(ids, rho, (n,)), scatter(ids, p, (n,))
        self.writer.set_attributes(self.spec.state_attributes(stepper))
        self.writer.write_frame(stepper.time, x, v, rho, p, exists=exists, energy=energy)
        self.destination.publish(self.writer.path)
        stepper.timers.add("output", time.perf_counter() - t0)

    def add_tracers(self, tracer_ids, parents):
        """Tracers were seeded: put them in the table (and the file, if not yet created)."""
        self.table.extend(tracer_ids, 0.0, KIND_TRACER, parent=parents)
        if not self.provisional:
            if self.writer.frames_written:
                raise RuntimeError("tracers seeded after the history was started")
            self.writer.close()
            self.writer = self._open(self.path)
            return
        part = self.writer
        part.close()
        self.writer = self._open(self.path)
        copy_frames(part.path, self.writer)
        if self.writer.frames_written:
            self.destination.publish(self.writer.path)
        os.remove(part.path)
        self.provisional = False

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        closed = False
        try:
            self.writer.close()
            closed = True
        finally:  # a run that did not complete never replaces an existing out
            self.destination.finish(self.writer.path, self.writer.frames_written,
                                    complete=kind is None and closed)
        return False


def scatter(ids, values, shape):
    """``values`` of the particles ``ids`` in an array of ``shape``, NaN elsewhere."""
    out = np.full(shape, np.nan, dtype=values.dtype)
    out[ids] = values
    return out


def copy_frames(path, writer):
    """Copy every frame of the history at ``path`` into ``writer`` (more particles, the
    extra ones missing), one frame at a time."""
    import netCDF4

    dim = writer.dimension
    with NETCDF_LOCK, netCDF4.Dataset(path) as src:
        src.set_auto_mask(False)
        n_old = src.dimensions[schema.TRAJECTORY_DIM].size
        n = writer.n_particles
        for k in range(layout.complete_frames(src)):
            frame = layout.read_frame(src, k, dim)
            exists = np.zeros(n, dtype=bool)
            exists[:n_old] = frame.exists
            old = np.arange(n_old)
            x = scatter(old, frame.position, (n, dim))
            v = scatter(old, frame.velocity, (n, dim))
            rho = scatter(old, frame.density, (n,))
            p = scatter(old, frame.pressure, (n,))
            energy = frame.energy if writer.energy else None
            writer.write_frame(frame.time, x, v, rho, p, exists=exists, energy=energy)
