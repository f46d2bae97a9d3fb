"""Resuming a run from the last frame of its history (``python -m solver run SCENE --out
F.nc --resume [--set end_time=...]``).

The state of a run between two steps is its particles' positions and velocities, the
walls' effective masses (the wall pass sets them from the last evaluation: ``rho_w *
volume``, and a frame records ``rho_w``), the fluid's density where the scheme carries it
(``numerics.scheme = "delta"``: integrated by the continuity equation, and stored as it is
in every frame), the time, and the ``|v|max`` and ``|a|max`` that choose the next step (the
``resume_*`` attributes, updated with every frame; data_schema.md). Summation density
(``"paper"``) is summed afresh at every evaluation, so there the stored density matters
only for the walls.

Particles born during the run are part of the state too. Tracers already seeded are
particles of the file (kind tracer, with their parent); tracers not yet seeded are seeded
when the resumed run reaches ``tracers.start``. An inlet's state is in the attributes
``resume_inlet`` (layers injected so far, the time it closed or NaN) and
``resume_inlet_nozzle`` (the ids still inside the nozzle, as ``[start, stop)`` ranges):
the particles it injected exist in the file from their birth.

Either backend resumes either's history (the state is the same; results agree up to
rounding, as between the backends themselves).

What a frame records is the whole state only because every frame also puts the
particles' storage rows in a canonical order and rebuilds the neighbour list
(:meth:`solver.integrator.Stepper.refresh_density`): the sums of the next steps then run
in the order a resumed run takes too, and it continues bit for bit. Files written before
that (no ``resume_version``, :data:`STATE_VERSION`) would continue only to rounding, which
a chaotic flow grows to a fraction of the spacing.

Refused before any work, with a message: a damaged file (a chunk that fails its fletcher32
checksum, :func:`solver.core.integrity.verify_history`, which reads every variable of every
frame once), a file without the ``resume_*`` attributes (or, for a scene with an inlet,
without ``resume_inlet``), one of an older state version or written by another solver
version (``code_version``), a file whose fields are stored at less than the run's precision
(``output.precision = "float32"`` in a float64 run: the velocities would restart rounded),
a scene that differs from the file's in anything but ``end_time`` and
``numerics.max_steps``, and a history already at ``end_time``.
"""

from __future__ import annotations

import dataclasses
import errno
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .core import layout
from .core.integrity import verify_history
from .core.netcdf_lock import NETCDF_LOCK
from .core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

#: Keys a resumed run may change.
CHANGEABLE = ("end_time", "numerics.max_steps")

#: The state attributes every resumable history has.
REQUIRED = ("resume_step", "resume_vmax", "resume_amax", "scene_toml")

#: What the frames and ``resume_*`` attributes record of a run's state (the
#: ``resume_version`` attribute): 2, the whole of it, frames in canonical storage order
#: (module docstring); files without it recorded all but the storage order.
STATE_VERSION = 2


@dataclass(frozen=True)
class InletState:
    """An inlet's state at a frame: layers injected, when it closed (None: open), and the
    ids of the particles still inside its nozzle."""

    layers: int
    closed_at: float | None
    nozzle: np.ndarray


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
    inlet: InletState | None = None
    full_precision: bool = True


def read_last_frame(path) -> LastFrame:
    """The last frame of the history at ``path`` and the state stored with it."""
    import netCDF4

    with NETCDF_LOCK, netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        names = ds.ncattrs()
        missing = [a for a in REQUIRED if a not in names]
        if missing:
            raise ValueError(f"--resume: {path} has no {', '.join(missing)}: it was not "
                             "written by a solver that can resume")
        k = layout.complete_frames(ds) - 1
        if k < 0:
            raise ValueError(f"--resume: {path} has no frame")
        dim = int(ds.getncattr("dimension"))
        last = layout.read_frame(ds, k, dim)  # either layout, static walls filled in
        _check_state_time(ds, last.time, path)
        _check_version(ds, path)
        return LastFrame(
            time=last.time, step=int(ds.getncattr("resume_step")),
            vmax=float(ds.getncattr("resume_vmax")), amax=float(ds.getncattr("resume_amax")),
            position=last.position.astype(np.float64),
            velocity=last.velocity.astype(np.float64),
            density=last.density.astype(np.float64),
            kind=np.asarray(ds["kind"][:], dtype=np.int8),
            parent=np.asarray(ds["parent"][:], dtype=np.int64) if "parent" in ds.variables
            else None,
            scene_toml=str(ds.getncattr("scene_toml")),
            inlet=_read_inlet(ds),
            full_precision=ds["density"].dtype.itemsize >= ds["x"].dtype.itemsize)


def _check_state_time(ds, time, path):
    """The ``resume_*`` state must be the last complete frame's: a kill in the instant
    between a frame's attributes and its time reaching the disk leaves them a frame apart
    (solver.core.history.HistoryWriter.write_frame). Files from before ``resume_time``
    are taken as they are."""
    if "resume_time" not in ds.ncattrs():
        return
    state_time = float(ds.getncattr("resume_time"))
    if not math.isclose(state_time, time, rel_tol=1e-6, abs_tol=1e-12):
        raise ValueError(f"--resume: {path}'s resume state is for t = {state_time:.6g} s "
                         f"but its last complete frame is at t = {time:.6g} s (the run was "
                         "killed while writing a frame): run it again without --resume")


def _check_version(ds, path):
    """The file's state must be this solver's: :data:`STATE_VERSION`, the same
    ``code_version`` (another version's steps would not be the uninterrupted run's)."""
    names = ds.ncattrs()
    version = int(ds.getncattr("resume_version")) if "resume_version" in names else 1
    if version != STATE_VERSION:
        raise ValueError(f"--resume: {path} records resume state version {version}, this "
                         f"solver resumes version {STATE_VERSION} (its frames "
                         f"{'lack' if version < STATE_VERSION else 'hold another'} part of "
                         "the state: the particles' storage order), so it cannot be "
                         "continued exactly: rerun it without --resume")
    code = str(ds.getncattr("code_version")) if "code_version" in names else "unknown"
    if code != __version__:
        raise ValueError(f"--resume: {path} was written by solver {code}, this is "
                         f"{__version__}: another version's steps differ, so it cannot be "
                         "continued exactly: rerun it without --resume (or with that version)")


def _read_inlet(ds) -> InletState | None:
    if "resume_inlet" not in ds.ncattrs():
        return None
    layers, closed_at = np.asarray(ds.getncattr("resume_inlet"), dtype=np.float64)[:2]
    ranges = np.asarray(ds.getncattr("resume_inlet_nozzle"), dtype=np.int64).reshape(-1, 2)
    nozzle = np.concatenate([np.arange(a, b) for a, b in ranges] + [np.zeros(0, np.int64)])
    return InletState(int(layers), None if math.isnan(closed_at) else float(closed_at),
                      nozzle.astype(np.int64))


def state_attributes(stepper, stages) -> dict:
    """The ``resume_*`` attributes of the stepper's state now (written with every frame)."""
    attrs = {"resume_step": stepper.step_count, "resume_vmax": float(stepper.vmax),
             "resume_amax": float(stepper.amax), "resume_time": float(stepper.time),
             "resume_version": STATE_VERSION}
    inlet = _inlet_of(stages)
    if inlet is not None:
        closed = math.nan if inlet.closed_at is None else float(inlet.closed_at)
        attrs["resume_inlet"] = np.array([inlet.created, closed], dtype=np.float64)
        nozzle = np.sort(stepper.ids[stepper.kind == KIND_INLET])
        attrs["resume_inlet_nozzle"] = _ranges(nozzle)
    return attrs


def _ranges(ids) -> np.ndarray:
    """Sorted ids as flat ``[start, stop)`` pairs (``[0, 0]`` for none)."""
    if ids.size == 0:
        return np.zeros(2, dtype=np.int64)
    breaks = np.flatnonzero(np.diff(ids) != 1)
    starts = np.concatenate([ids[:1], ids[breaks + 1]])
    stops = np.concatenate([ids[breaks] + 1, ids[-1:] + 1])
    return np.column_stack([starts, stops]).reshape(-1).astype(np.int64)


def _inlet_of(stages):
    return next((s.inlet for s in stages if hasattr(s, "inlet")), None)


def check_resumable(scene, out) -> None:
    """Refuse, before any work, what cannot be resumed (module docstring)."""
    out = Path(out)
    if not out.is_file():
        raise FileNotFoundError(errno.ENOENT, f"--resume: {out} does not exist: expected the "
                                              "history of the run to continue")
    verify_history(out, "--resume")
    frame = read_last_frame(out)
    _check_same_scene(scene, frame, out)
    if scene.inlet is not None and frame.inlet is None:
        raise ValueError(f"--resume: {out} has no resume_inlet attribute: it was written by "
                         "a solver that could not resume a scene with an [inlet]")
    if not frame.full_precision:
        raise ValueError(f"--resume: {out} stores its fields at less than the run's "
                         "precision (output.precision = 'float32'), so the state cannot be "
                         "restarted exactly; rerun with output.precision = 'float64'")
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


def restore(stepper, table, frame: LastFrame, stages=()) -> None:
    """Put the stepper (made and initialised for the scene, its stages prepared) in the
    state of ``frame``: the inlet's particles and state, the tracers the file holds (added
    to the stepper and the particle table), positions, velocities, densities, the walls'
    masses, the time and the step limits. Works on either backend (host or device arrays).
    """
    inlet = _inlet_of(stages)
    if inlet is not None:
        _restore_inlet(stepper, inlet, frame.inlet)
    tracers = np.flatnonzero(frame.kind == KIND_TRACER)
    if tracers.size and tracers[0] != table.size:
        # Tracer ids follow the inlet's: an inlet open to the end of the run reserves more
        # particles for a later end_time, and the file's tracers sit where those would go.
        raise ValueError(f"--resume: this end_time gives the inlet {table.size - tracers[0]:+d} "
                         "particles, but the history's tracers take the ids after the "
                         "inlet's: expected inlet.close_time (or the original end_time)")
    if tracers.size:
        n = tracers.size
        stepper.add_particles(tracers, frame.position[tracers], frame.velocity[tracers],
                              np.zeros(n), np.full(n, KIND_TRACER, dtype=np.int8))
        table.extend(tracers, 0.0, KIND_TRACER, parent=frame.parent[tracers])
    ids = stepper.ids.copy()
    walls = stepper.kind == KIND_BOUNDARY
    _check_particles(ids, walls, frame)
    _assign(stepper, "position", frame.position[ids])
    _assign(stepper, "velocity", frame.velocity[ids])
    _assign(stepper, "density", frame.density[ids])
    mass = _host(stepper.mass).astype(np.float64)
    mass[walls] = frame.density[ids[walls]] * stepper.volume
    _assign(stepper, "mass", mass)
    stepper.sort_by_cell(canonical=True)  # the order the frame's run continued in
    stepper.time, stepper.step_count = frame.time, frame.step
    stepper.vmax, stepper.amax = frame.vmax, frame.amax


def _check_particles(ids, walls, frame: LastFrame) -> None:
    """The scene's particles must be the file's: every id in it, walls where it has walls
    (the same scene text can build other particles in another solver version)."""
    n = frame.kind.size
    file_walls = frame.kind == KIND_BOUNDARY
    if ids.max() >= n or not file_walls[ids[walls]].all() or file_walls.sum() != walls.sum():
        raise ValueError(f"--resume: the history's {n} particles are not the scene's "
                         f"{ids.size} ({int(walls.sum())} walls): it was run with other "
                         "particles, so it cannot be continued")


def _restore_inlet(stepper, inlet, state: InletState) -> None:
    """Inject the layers the file's run had injected (positions come with the frame), mark
    which are still in the nozzle, and the inlet's schedule state."""
    per, first = inlet.per_layer, inlet.first_id
    have = first + inlet.created * per
    born = first + state.layers * per
    if born > have:
        ids = np.arange(have, born, dtype=np.int64)
        dim = stepper.scene.dimension
        stepper.add_particles(ids, np.zeros((ids.size, dim)), np.zeros((ids.size, dim)),
                              np.full(ids.size, inlet.particle_mass),
                              np.full(ids.size, KIND_INLET, dtype=np.int8))
    rows = np.flatnonzero(stepper.kind == KIND_INLET)
    released = rows[~np.isin(stepper.ids[rows], state.nozzle)]
    if released.size:
        stepper.set_kind(released, KIND_FLUID)
    inlet.created = state.layers
    inlet.closed_at = state.closed_at
    inlet.is_open = state.closed_at is None


def _host(array) -> np.ndarray:
    return array.copy_to_host() if hasattr(array, "copy_to_host") else np.asarray(array)


def _assign(stepper, name, values) -> None:
    """Set a per-particle array of the stepper, on the host or on the device."""
    array = getattr(stepper, name)
    if hasattr(array, "copy_to_device"):
        array.copy_to_device(np.ascontiguousarray(values, dtype=array.dtype))
    else:
        array[:] = values
