"""Resuming a run from the last frame of its history (``python -m solver run SCENE --out
F.nc --resume [--set end_time=...]``).

The state of a run between two steps is its particles' positions and velocities (density is
summed afresh at every evaluation; docs/method.md §1), the walls' effective masses (the wall
pass sets them from the last evaluation: ``rho_w * volume``, and a frame records ``rho_w``),
the time, and the ``|v|max`` and ``|a|max`` that choose the next step (the ``resume_*``
attributes, updated with every frame; data_schema.md). Tracers already seeded are particles
of the file (kind tracer, with their parent); tracers not yet seeded are seeded when the
resumed run reaches ``tracers.start``.

Not resumable (refused with a message): a scene with an ``[inlet]`` (its injection state is
not in the file), a scheme other than ``"paper"`` (its density is carried in time), the CUDA
backend, a file without the ``resume_*`` attributes, and a scene
that differs from the file's in anything but ``end_time`` and ``numerics.max_steps``.
"""

from __future__ import annotations

import dataclasses
import errno
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .core import layout, schema
from .core.schema import KIND_BOUNDARY, KIND_TRACER

#: Keys a resumed run may change.
CHANGEABLE = ("end_time", "numerics.max_steps")


@dataclass(frozen=True)
class LastFrame:
    """What a history holds of its run's state at its last frame (rows are particle ids)."""

    time: float
    step: int
    vmax: float
    amax: float
    position: np.ndarray
    velocity: np.ndarray
    density: np.ndarray
    kind: np.ndarray
    parent: np.ndarray | None
    scene_toml: str


def read_last_frame(path) -> LastFrame:
    """The last frame of the history at ``path`` and the state stored with it."""
    import netCDF4

    with netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        missing = [a for a in ("resume_step", "resume_vmax", "resume_amax", "scene_toml")
                   if a not in ds.ncattrs()]
        if missing:
            raise ValueError(f"--resume: {path} has no {', '.join(missing)}: it was not "
                             "written by a solver that can resume")
        k = ds.dimensions[schema.OBS_DIM].size - 1
        if k < 0:
            raise ValueError(f"--resume: {path} has no frame")
        dim = int(ds.getncattr("dimension"))
        last = layout.read_frame(ds, k, dim)  # either layout, static walls filled in
        return LastFrame(
            time=last.time, step=int(ds.getncattr("resume_step")),
            vmax=float(ds.getncattr("resume_vmax")), amax=float(ds.getncattr("resume_amax")),
            position=last.position.astype(np.float64),
            velocity=last.velocity.astype(np.float64),
            density=last.density.astype(np.float64),
            kind=np.asarray(ds["kind"][:], dtype=np.int8),
            parent=np.asarray(ds["parent"][:], dtype=np.int64) if "parent" in ds.variables
            else None,
            scene_toml=str(ds.getncattr("scene_toml")))


def check_resumable(scene, out, backend: str) -> None:
    """Refuse, before any work, what cannot be resumed (module docstring)."""
    out = Path(out)
    if not out.is_file():
        raise FileNotFoundError(errno.ENOENT, f"--resume: {out} does not exist: expected the "
                                              "history of the run to continue")
    if backend != "cpu":
        raise ValueError("--resume: only the cpu backend can resume a run")
    if scene.inlet is not None:
        raise ValueError("--resume: a scene with an [inlet] cannot be resumed (its injection "
                         "state is not stored in the history)")
    if scene.numerics.scheme != "paper":
        # The delta scheme carries density in time; restarting it from the frame's stored
        # density is exact only in float64 output and is not tested yet.
        raise ValueError(f"--resume: numerics.scheme = {scene.numerics.scheme!r} cannot be "
                         "resumed yet (its density is integrated, not summed); only 'paper'")
    frame = read_last_frame(out)
    _check_same_scene(scene, frame, out)
    if not frame.time < scene.end_time:
        raise ValueError(f"--resume: {out} already reaches t = {frame.time:.6g} s, not before "
                         f"end_time {scene.end_time!r}: expected --set end_time=<later>")


def _check_same_scene(scene, frame: LastFrame, out) -> None:
    from .scene import scene_from_toml

    before = scene_from_toml(frame.scene_toml, name=scene.name, source=scene.source)
    before = dataclasses.replace(
        before, end_time=scene.end_time, toml_text=scene.toml_text,
        numerics=dataclasses.replace(before.numerics, max_steps=scene.numerics.max_steps))
    if before == scene:
        return
    differing = [f.name for f in dataclasses.fields(scene)
                 if getattr(before, f.name) != getattr(scene, f.name)]
    raise ValueError(f"--resume: the scene differs from the one {out} was run with "
                     f"({', '.join(differing)}): only {' and '.join(CHANGEABLE)} may change")


def restore(stepper, table, frame: LastFrame) -> None:
    """Put the stepper (made and initialised for the scene) in the state of ``frame``; add
    the tracers the file holds to it and to the particle table."""
    tracers = np.flatnonzero(frame.kind == KIND_TRACER)
    if tracers.size and tracers[0] >= stepper.ids.size:
        n = tracers.size
        stepper.add_particles(tracers, frame.position[tracers], frame.velocity[tracers],
                              np.zeros(n), np.full(n, KIND_TRACER, dtype=np.int8))
        table.extend(tracers, 0.0, KIND_TRACER, parent=frame.parent[tracers])
    ids = stepper.ids
    stepper.position[:] = frame.position[ids]
    stepper.velocity[:] = frame.velocity[ids]
    walls = stepper.kind == KIND_BOUNDARY
    stepper.mass[walls] = frame.density[ids[walls]] * stepper.volume
    stepper.sort_by_cell()
    stepper.time, stepper.step_count = frame.time, frame.step
    stepper.vmax, stepper.amax = frame.vmax, frame.amax
