"""Run a scene: build its particles, step them, write the history, report a summary.

A run is a sequence of stages, like the step itself: the stepper's (density, forces,
integration, ...), and around them the stages the scene declares (:func:`run_stages`: the
inlet's injection and closing, tracer seeding), which the loop calls at fixed points
(before the first evaluation, after each step, at each stop time, at the end).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .core.history import HistoryWriter
from .core.netcdf_lock import NETCDF_LOCK
from .core.output_guard import atomic_output, check_outputs, disk_full_error
from .core.schema import ENERGY_VARIABLES, KIND_FLUID, KIND_TRACER, NO_PARENT, STATIC_KINDS
from .geometry import build_particles
from .inlet import Inlet, InletStage
from .integrator import SimulationError, Stepper
from .output_file import OVERWRITE_HINT, Destination
from .preflight import check_size, check_threads
from .resume import check_resumable, read_last_frame, restore, state_attributes
from .tracers import TracerSeeding

BACKENDS = ("cpu", "cuda")


@dataclass
class RunSummary:
    """What a run did, for people (``str``) and for scripts (``to_json``)."""

    scene: str
    out: str
    backend: str
    status: str  # "completed" | "unstable" | "interrupted" | "failed" (any other error)
    particles: dict
    steps: int
    frames: int
    simulated_time: float
    wall_seconds: float
    compile_seconds: float  # set-up and the first evaluation (numba compiles or loads here)
    stepping_seconds: float  # time steps and output, without compilation
    particle_steps_per_second: float
    dt_min: float
    dt_max: float
    smoothing_length: float
    threads: int
    neighbour_list_builds: int = 0
    stage_seconds: dict = field(default_factory=dict)
    message: str = ""

    def to_json(self, path) -> None:
        """Write the summary as JSON to ``path``, atomically (a temporary file beside it,
        renamed when complete; the folder created if missing)."""
        with atomic_output(path) as temporary:
            temporary.write_text(json.dumps(asdict(self), indent=2) + "\n")

    def __str__(self) -> str:
        p = self.particles
        share = ""
        total = sum(self.stage_seconds.values()) or 1.0
        if self.stage_seconds:
            share = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in self.stage_seconds.items())
        lines = [
            f"{self.status}: scene {self.scene!r} -> {self.out}",
            f"  particles   {p['total']:,} ({p['fluid']:,} fluid, {p['boundary']:,} boundary)",
            (f"  steps       {self.steps:,} to t = {self.simulated_time:.6g} s "
            f"(dt {self.dt_min:.3g} .. {self.dt_max:.3g} s), {self.frames} frames, "
            f"{self.neighbour_list_builds:,} neighbour-list builds"),
            (f"  wall time   {self.wall_seconds:.2f} s ({self.compile_seconds:.2f} s set-up "
            f"and compilation), {self.threads} threads"),
            f"  throughput  {self.particle_steps_per_second:.3g} particle-steps/s",
        ]
        if share:
            lines.append(f"  step share  {share}")
        if self.message:
            lines.append(f"  {self.message}")
        return "\n".join(lines)


def history_attributes(scene, stepper) -> dict:
    """Every physical and numerical parameter a reader needs to recompute SPH sums."""
    fl, nm = scene.fluid, scene.numerics
    attrs = {
        "scene": scene.name,
        "kernel": scene.kernel,
        "dimension": scene.dimension,
        "spacing": scene.spacing,
        "smoothing_length": stepper.kernel.h,
        "neighbours": scene.neighbours,
        "rho0": fl.rho0,
        "c_s": fl.c_s,
        "gamma": fl.gamma,
        "alpha": nm.alpha,
        "beta": nm.beta,
        "xsph_eps": nm.xsph_eps,
        "shifting": nm.shifting,
        "dt_mode": "fixed" if nm.dt is not None else "adaptive",
        "kernel_gradient_moment": stepper.gradient_moment,
        "viscosity": fl.viscosity,
        "background_pressure": fl.background_pressure,
        "clamp_negative_pressure": fl.clamp_negative_pressure,
        "periodic": np.asarray(scene.domain.periodic, dtype=np.int8),
        "domain_lower": np.asarray(scene.domain.lower, dtype=np.float64),
        "domain_upper": np.asarray(scene.domain.upper, dtype=np.float64),
        "precision": nm.precision,
        "output_precision": _output_precision(scene),
        "code_version": __version__,
        "scene_toml": scene.toml_text,
    }
    if scene.gravity is not None:
        attrs["gravity"] = np.asarray(scene.gravity, dtype=np.float64)
        attrs["gravity_ramp_time"] = float(nm.gravity_ramp_time)
    return attrs


class EnergyBudget:
    """The fluid's energy budget of a frame (data_schema.md, *Energy budget*): kinetic
    ``sum 1/2 m |v|^2``, potential ``-sum m g . x`` and compressional ``sum m e(rho)``
    over the fluid particles, and ``dissipated_energy = E(first frame) - E``, E their sum.

    ``e`` is the specific internal energy of the Tait fluid, ``de = p / rho^2 drho`` from
    ``e(rho0) = 0``: for ``p = B ((rho/rho0)^gamma - 1) + p_bg``,
    ``e = B [(rho^(gamma-1)/rho0^gamma - 1/rho0)/(gamma-1) + 1/rho - 1/rho0]
    + p_bg (1/rho0 - 1/rho)``. With ``clamp_negative_pressure`` the pressure that acts is
    ``max(p, 0)``, which does no work below the density ``rho_c`` where ``p = 0``: there
    ``e = e(rho_c)``. Computed in float64 whatever the run's precision.
    """

    def __init__(self, rho0, tait_b, gamma, background, clamp, gravity, dimension):
        self.rho0, self.b, self.gamma = float(rho0), float(tait_b), float(gamma)
        self.background, self.dimension = float(background), int(dimension)
        self.gravity = None if gravity is None else np.asarray(gravity, np.float64)[:dimension]
        self.rho_floor = 0.0
        if clamp and self.background < self.b:  # p = 0 at rho_c; below it no work
            self.rho_floor = self.rho0 * (1.0 - self.background / self.b) ** (1.0 / self.gamma)
        self.reference = None  # E of the first frame

    @classmethod
    def of(cls, scene, stepper) -> EnergyBudget:
        fl = scene.fluid
        return cls(fl.rho0, stepper.tait_b, fl.gamma, fl.background_pressure,
                   fl.clamp_negative_pressure, stepper.full_gravity, scene.dimension)

    def specific_internal_energy(self, rho) -> np.ndarray:
        """``e(rho)`` [J kg-1] (class docstring), written in ``rho / rho0 - 1`` so that it
        keeps its digits near rho0, where it is second order in the compression."""
        rho = np.maximum(np.asarray(rho, dtype=np.float64), self.rho_floor)
        delta = rho / self.rho0 - 1.0
        g1 = self.gamma - 1.0
        log_ratio = np.log1p(delta)
        # (ratio^(gamma-1) - 1) / (gamma-1), -> log(ratio) as gamma -> 1
        power = np.expm1(g1 * log_ratio) / g1 if g1 != 0.0 else log_ratio
        inverse = -delta / (1.0 + delta)  # rho0/rho - 1
        return (self.b * (power + inverse) - self.background * inverse) / self.rho0

    def parts(self, mass, position, velocity, density) -> tuple[float, float, float]:
        """(kinetic, potential, compressional) of the particles given (the fluid's)."""
        mass = np.asarray(mass, dtype=np.float64)
        velocity = np.asarray(velocity, dtype=np.float64)
        kinetic = 0.5 * float(np.dot(mass, np.einsum("ij,ij->i", velocity, velocity)))
        potential = 0.0
        if self.gravity is not None:
            potential = -float(np.dot(mass, np.asarray(position, np.float64) @ self.gravity))
        compressional = float(np.dot(mass, self.specific_internal_energy(density)))
        return kinetic, potential, compressional

    def frame(self, mass, position, velocity, density) -> dict:
        """The budget of one frame by variable name; the first frame's total is the
        reference of ``dissipated_energy`` unless one was set (a resumed run's)."""
        kinetic, potential, compressional = self.parts(mass, position, velocity, density)
        total = kinetic + potential + compressional
        if self.reference is None:
            self.reference = total
        return dict(zip(ENERGY_VARIABLES,
                        (kinetic, potential, compressional, self.reference - total)))


def _output_precision(scene):
    """The stored fields' precision: float32 if the run or ``output.precision`` is."""
    if "float32" in (scene.numerics.precision, scene.output.precision):
        return "float32"
    return "float64"


def _threads(threads):
    import numba

    if threads is not None:
        numba.set_num_threads(int(threads))
    return numba.get_num_threads()


@dataclass(frozen=True)
class RunOptions:
    """How to run (not what: that is the scene): see :func:`run`."""

    backend: str = "cpu"
    progress: bool = True
    threads: int | None = None
    summary_json: str | os.PathLike | None = None
    overwrite: bool = False
    resume: bool = False


def check_run(scene, out, options: RunOptions) -> Destination:
    """Every check that needs no particle, before any work: the backend, the threads, the
    outputs (``out`` and ``summary_json``: a folder? the scene file, or each other? exists
    without ``overwrite``? being written by another run?
    :func:`solver.core.output_guard.check_outputs`) and the run's size
    (:mod:`solver.preflight`). Returns the destination."""
    if options.backend not in BACKENDS:
        raise ValueError(f"unknown backend {options.backend!r}; available: "
                         f"{', '.join(BACKENDS)}")
    check_threads(options.threads)
    inputs = _scene_inputs(scene)
    check_outputs({"--out": out, "--summary-json": options.summary_json}, inputs,
                  overwrite=options.overwrite, may_exist=[out] if options.resume else (),
                  hint=OVERWRITE_HINT)
    destination = Destination(out, overwrite=options.overwrite, inputs=inputs,
                              extends=options.resume)
    if options.resume:
        check_resumable(scene, out)
    check_size(scene, destination.out)
    return destination


def _scene_inputs(scene) -> dict:
    """The run's input files, which no output may be: the scene's TOML file, if any."""
    source = getattr(scene, "source", "")
    return {"scene": source} if source and os.path.isfile(source) else {}


def run(scene, out, *, backend: str = "cpu", progress: bool = True, threads=None,
        summary_json=None, overwrite: bool = False, resume: bool = False) -> RunSummary:
    """Simulate ``scene`` and write its particle history to ``out`` (netCDF, CF-1.11).

    The run is the step (the stepper's stages) plus the stages the scene declares
    (:func:`run_stages`: an inlet, tracer seeding); a scene without them runs none of
    their code.

    Parameters
    ----------
    scene : solver.scene.Scene or str
        A scene object, a bundled scene name or a path to a scene TOML file.
    out : path
        The history file to write. It is written beside ``out`` and put in place when the
        run ends, however it ends (:mod:`solver.output_file`); a run that ends before its
        first frame leaves no file.
    backend : {"cpu", "cuda"}
        Where to compute. ``"cuda"`` needs an NVIDIA GPU and numba-cuda (or the CUDA
        simulator, ``NUMBA_ENABLE_CUDASIM=1``) and fails at once without them.
    progress : bool
        Show the progress over simulated time (dt, particle-steps per second) on stderr:
        a tqdm bar on a terminal, a plain line every 10% or 30 s in a log
        (:func:`solver.core.progress.progress_bar`).
    threads : int, optional
        numba threads for the CPU backend (default: numba's, i.e. all cores).
    summary_json : path, optional
        Also write the summary as JSON (atomically, when the run ends).
    overwrite : bool
        Replace an existing ``out`` (when the run completes) and ``summary_json``. Without
        it an existing one is refused (FileExistsError) before any work.
    resume : bool
        Continue the history ``out`` from its last frame to the scene's ``end_time``
        (:mod:`solver.resume`: the scene must be the file's but for ``end_time`` and
        ``numerics.max_steps``; inlets, tracers, either scheme and either backend resume).
        The extended history replaces ``out`` when the run ends.

    Returns
    -------
    RunSummary
        Raises :class:`solver.SimulationError` (with the summary as ``.summary``) if the run
        goes unstable or its density leaves ``numerics.max_density_deviation``, with the
        last good state as its final frame; the file stays valid. On Ctrl-C the file is
        closed cleanly with every frame so far and ``KeyboardInterrupt`` propagates.
        A run that does not complete never replaces an existing ``out`` (``overwrite``):
        its history is kept beside it as ``NAME.partial.nc`` (the summary's ``out`` and
        message name both). A full disk is raised as
        :class:`~solver.core.output_guard.DiskFullError` ("no space left on DEVICE
        writing FILE"), with the summary as ``.summary``.
        Refused before any work: an existing ``out`` or ``summary_json`` without
        ``overwrite`` (FileExistsError), ``summary_json`` the same file as ``out`` or
        either the scene file (ValueError), another live run writing ``out``
        (OutputBusyError), ``out`` a folder (IsADirectoryError), a run too large for this
        machine or needing too many steps (SceneError, naming the key;
        :mod:`solver.preflight`), bad ``threads`` (ValueError).
    """
    from .scene import Scene, load_scene

    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    options = RunOptions(backend, progress, threads, summary_json, overwrite, resume)
    destination = check_run(scene, out, options)
    with destination:
        try:
            return _run_to(scene, destination, options)
        except (OSError, RuntimeError) as err:
            full = disk_full_error(err, destination.out)
            if full is None or full is err:
                raise
            full.summary = getattr(err, "summary", None)
            raise full from err


def _run_to(scene, destination, options: RunOptions) -> RunSummary:
    """The run itself, with the output locked (:func:`run`).

    Ctrl-C is caught by a latch (:func:`_sigint_latch`) from the start: during start-up
    it still interrupts at once, and is also remembered, so that one swallowed on its way
    (an interrupt inside a callback from compiled code is only printed as "Exception
    ignored") stops the run right after start-up instead of being lost; from the first
    step on it is raised between steps.
    """
    wall0 = time.perf_counter()
    nthreads = _threads(options.threads)
    with _sigint_latch() as interrupted:
        stepper, table, stages = _start(scene, options.backend)
        resumed_at = None
        if options.resume:
            frame = read_last_frame(destination.out)
            restore(stepper, table, frame, stages)
            resumed_at = frame.time
        interrupted.hold()
        interrupted.check()
        compile_seconds = time.perf_counter() - wall0
        loop = _StepLoop(scene, stepper, stages, options.progress)
        if resumed_at is not None:
            loop.message = f"resumed from t = {resumed_at:.6g} s (step {stepper.step_count})"
        output = _Output(destination, table, HistorySpec(
            scene.dimension, history_attributes(scene, stepper),
            f"SPH particle history of scene {scene.name}", layout=scene.output.layout,
            provisional=_provisional(stages, resumed_at), density_check=_DensityCheck(scene),
            resume_from=destination.out if options.resume else None,
            state_attributes=lambda s: state_attributes(s, stages),
            energy=EnergyBudget.of(scene, stepper)))
        # The latch outlives the output, so a Ctrl-C cannot land between closing the
        # temporary file and putting it in place.
        report = _Report(loop, output, options, (wall0, compile_seconds, nthreads))
        with report, output:
            loop.run(output, interrupted, resumed_at)
    return report.summary


class _Report:
    """The summary of a run, however its loop ends (completed, unstable, interrupted):
    made and written (``summary_json``) on the way out, and attached to the exception
    (``.summary``) so that a caller (the CLI) can still report the run."""

    def __init__(self, loop, output, options, clocks):
        self.loop, self.output, self.options, self.clocks = loop, output, options, clocks
        self.summary = None

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        loop, output, destination = self.loop, self.output, self.output.destination
        out = destination.kept or destination.out  # where this run's frames are
        where = _where(output.frames_written, destination)
        if kind is not None and issubclass(kind, KeyboardInterrupt):
            loop.status = "interrupted"
            loop.message = (f"interrupted at step {loop.stepper.step_count}, t = "
                            f"{loop.stepper.time:.6g} s; {where}")
        elif exc is not None and not isinstance(exc, SimulationError):
            loop.status = "failed"
            cause = disk_full_error(exc, destination.out) or exc
            loop.message = _join(loop.message, f"stopped: {' '.join(str(cause).split())}; "
                                               f"{where}")
        elif destination.kept is not None:  # unstable
            loop.message = _join(loop.message, where)
        loop.close()
        wall0, compile_seconds, nthreads = self.clocks
        self.summary = loop.summary(out, self.options.backend, output.frames_written, wall0,
                                    compile_seconds, nthreads)
        if exc is not None:
            with contextlib.suppress(AttributeError):  # an exception without a __dict__
                exc.summary = self.summary
        if self.options.summary_json is not None:
            self.summary.to_json(self.options.summary_json)
        return False


def _where(frames, destination) -> str:
    """Where a run that stopped left its frames, and what became of the old ``out``."""
    out, kept = destination.out, destination.kept
    if not frames:
        return f"no frame written, {out} untouched"
    if kept is not None:
        return (f"{frames} frames in {kept}; {out}, which it was to overwrite, is kept as "
                "it was (the rerun did not complete)")
    return f"{frames} frames in {out}"


def _provisional(stages, resumed_at) -> bool:
    """Whether the history starts provisional: tracers seeded later, not yet seeded."""
    return any(stage.provisional_output and (resumed_at is None or resumed_at < stage.start)
               for stage in stages)


def _start(scene, backend):
    """Particles, stepper, particle table and stages, and the first evaluation (where numba
    compiles). A Ctrl-C inside compiled code surfaces as a SystemError: it is raised as
    the KeyboardInterrupt it was."""
    try:
        particles = build_particles(scene)
        stepper = make_stepper(scene, particles, backend)
        table = _ParticleTable(particles)
        stages = run_stages(scene, particles, table)
        for stage in stages:
            stage.prepare(stepper, table)
        stepper.initialise()
    except SystemError as err:
        if isinstance(err.__context__ or err.__cause__, KeyboardInterrupt):
            raise KeyboardInterrupt from err
        raise
    return stepper, table, stages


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


def _schedule(scene, stages) -> tuple[list[float], set[float]]:
    """(stops, frame times): steps land exactly on every frame time and stage stop time."""
    end_time, interval = scene.end_time, scene.output_interval
    n_frames = math.floor(end_time / interval * (1 + 1e-12)) + 1
    frame_times = [k * interval for k in range(n_frames)]
    if end_time - frame_times[-1] > 1e-9 * end_time:
        frame_times.append(end_time)
    stage_times = {t for stage in stages for t in stage.stop_times if t > 0.0}
    return sorted(set(frame_times[1:]) | stage_times), set(frame_times)


class _StepLoop:
    """The loop of a run: step to each stop, run the stages, write the frames, and keep
    what the summary reports (status, message, dt range, particle-steps, progress bar)."""

    def __init__(self, scene, stepper, stages, progress):
        self.scene, self.stepper, self.stages = scene, stepper, stages
        self.stops, self.frame_times = _schedule(scene, stages)
        self.status, self.message = "completed", ""
        self.dt_min, self.dt_max = math.inf, 0.0
        self.particle_steps = 0
        self.last_written_step = 0
        self.mach_warned = False
        self.bar = _progress_bar(progress, scene, scene.end_time)
        self.t_step0 = time.perf_counter()
        self.stepping_seconds = 0.0

    def run(self, output, interrupted, resumed_at=None) -> None:
        """Step to every stop; ``resumed_at``: the time of the last frame a resumed run
        continues from (its history holds the frames up to it)."""
        stepper, max_steps = self.stepper, self.scene.numerics.max_steps
        stops = self.stops
        if resumed_at is None:
            for stage in self.stages:
                stage.at_stop(0.0, stepper, output)
            self._write(output)
        else:
            self.last_written_step = stepper.step_count
            if self.bar is not None:  # the simulated time already done counts as done
                self.bar.update(stepper.time)
            stops = [t for t in stops if t > resumed_at + 1e-9 * max(1.0, resumed_at)]
        for t_next in stops:
            self._step_to(t_next, output, interrupted)
            for stage in self.stages:
                stage.at_stop(t_next, stepper, output)
            if t_next in self.frame_times:
                self._write(output)
                self.last_written_step = stepper.step_count
            interrupted.check()
            if max_steps is not None and stepper.step_count >= max_steps:
                self.message = _join(self.message, f"stopped at numerics.max_steps = {max_steps}")
                break
        for stage in self.stages:
            self.message = _join(self.message, stage.report(output))

    def _write(self, output) -> None:
        """A frame, checked (:class:`_DensityCheck`): a failed check ends the run unstable,
        its history ending at the last good frame."""
        try:
            output.write(self.stepper)
        except SimulationError as err:
            self.status, self.message = "unstable", _join(self.message, str(err))
            raise

    def _step_to(self, t_next, output, interrupted) -> None:
        stepper = self.stepper
        while stepper.time < t_next - 1e-12 * max(1.0, t_next):
            try:
                dt = stepper.step(t_next)
            except SimulationError as err:
                self.status, self.message = "unstable", _join(self.message, str(err))
                if stepper.step_count != self.last_written_step:
                    output.write(stepper, check=False)  # the last good state
                raise
            self.particle_steps += stepper.ids.size
            for stage in self.stages:
                stage.after_step(stepper)
            self.dt_min, self.dt_max = min(self.dt_min, dt), max(self.dt_max, dt)
            self._watch_mach()
            interrupted.check()
            self._show_progress(dt)

    def _watch_mach(self) -> None:
        """Warn once when the flow passes Mach 0.1 (|v|max > c_s / 10, to 0.1%): weakly
        compressible SPH keeps density errors ~ Mach^2 small only below it (docs/method.md
        §1)."""
        c_s, vmax = self.scene.fluid.c_s, self.stepper.vmax
        # A scene designed at exactly c_s = 10 U (taylor_green_2d) must not warn for the
        # round-off of its initial field.
        if self.mach_warned or not vmax > 0.1 * c_s * (1.0 + 1e-3):
            return
        self.mach_warned = True
        text = (f"|v|max = {vmax:.3g} m/s exceeds c_s / 10 = {0.1 * c_s:.3g} m/s "
                f"(Mach {vmax / c_s:.2g}) at t = {self.stepper.time:.6g} s: density errors "
                "grow as Mach^2; expected fluid.c_s >= 10 x the largest speed")
        warnings.warn(text, RuntimeWarning, stacklevel=2)
        self.message = _join(self.message, f"warning: {text}")

    def _show_progress(self, dt) -> None:
        if self.bar is None:
            return
        self.bar.update(dt)
        if self.stepper.step_count % 20 == 0:
            elapsed = time.perf_counter() - self.t_step0
            self.bar.set_postfix_str(
                f"dt={dt:.2e} s, {self.particle_steps / max(elapsed, 1e-9):.3g} p-steps/s",
                refresh=False)

    def close(self) -> None:
        """Close the progress bar and stop the stepping clock."""
        if self.bar is not None:
            self.bar.close()
        self.stepping_seconds = time.perf_counter() - self.t_step0

    def summary(self, out, backend, frames, wall0, compile_seconds, threads) -> RunSummary:
        stepper, stepping = self.stepper, self.stepping_seconds
        return RunSummary(
            scene=self.scene.name, out=str(out), backend=backend, status=self.status,
            particles=stepper.counts(), steps=stepper.step_count, frames=frames,
            simulated_time=stepper.time, wall_seconds=time.perf_counter() - wall0,
            compile_seconds=compile_seconds, stepping_seconds=stepping,
            particle_steps_per_second=self.particle_steps / max(stepping, 1e-12),
            dt_min=self.dt_min if self.dt_min < math.inf else 0.0, dt_max=self.dt_max,
            smoothing_length=stepper.kernel.h, threads=threads,
            neighbour_list_builds=stepper.list_builds,
            stage_seconds={k: round(v, 6) for k, v in stepper.timers.seconds.items()},
            message=self.message)


def make_stepper(scene, particles, backend: str = "cpu"):
    """The stepper of ``backend``: the CPU :class:`~solver.integrator.Stepper` or the CUDA one.

    Both expose the same interface (``initialise``, ``step``, ``refresh_density``,
    ``frame``, ``counts``, ``timers``, ``kernel``, ``ids``, ``time``, ``step_count``,
    ``list_builds``). Asking for CUDA where it cannot run raises at once; nothing falls back.
    """
    if backend == "cpu":
        return Stepper(scene, particles)
    if backend == "cuda":
        from .backends.cuda import CudaStepper

        return CudaStepper(scene, particles)
    raise ValueError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")


def _join(message: str, more: str) -> str:
    if not more:
        return message
    return f"{message}; {more}" if message else more


class _ParticleTable:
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


@dataclass(frozen=True)
class HistorySpec:
    """How a run's history file is made, besides its particles (:class:`_Output`).

    ``dimension``, ``attrs`` (:func:`history_attributes`), ``title`` and ``layout`` are
    those of a new file; ``provisional``: frames go to a provisional file until tracers are
    seeded; ``density_check(rho, stepper, frame)`` refuses a frame (SimulationError);
    ``resume_from``: the history a resumed run extends; ``state_attributes(stepper)``: the
    ``resume_*`` attributes written with every frame (:func:`solver.resume.state_attributes`);
    ``energy``: the fluid's energy budget written with every frame (:class:`EnergyBudget`).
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


class _Output:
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
        """A copy of ``history`` at ``path`` to append to; with room for more particles
        when the resumed run has more (an inlet open to a later end_time)."""
        shutil.copyfile(history, path)
        writer = HistoryWriter.reopen(path)
        if writer.n_particles < self.table.size:
            writer.close()
            smaller = path.with_name(path.name + ".grow")
            os.replace(path, smaller)
            writer = self._open(path)
            _copy_frames(smaller, writer)
            os.remove(smaller)
        writer.set_attributes({"scene_toml": self.attrs["scene_toml"]})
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
            x, v = _scatter(ids, x, (n, dim)), _scatter(ids, v, (n, dim))
            rho, p = _scatter(ids, rho, (n,)), _scatter(ids, p, (n,))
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
        _copy_frames(part.path, self.writer)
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


class _DensityCheck:
    """Stop a run whose fluid density leaves ``numerics.max_density_deviation``
    (docs/method.md §1: weak compressibility holds while |rho/rho0 - 1| stays small).

    Under summation density (the paper's scheme) only compression counts: eq. 24 drops at
    a free surface, where a particle misses neighbours, by up to ~40% with no
    compressibility error at all, while a too small c_s shows as compression (the Tait
    pressure pushes back only as rho grows). A scheme that carries its density (continuity:
    "delta", "corrected") has no such deficit, so there expansion counts too: a falling jet
    under the clamped pressure stretches to rho/rho0 ~ 0.7 before it breaks through a wall.
    """

    def __init__(self, scene):
        self.rho0 = scene.fluid.rho0
        self.c_s = scene.fluid.c_s
        self.carried = scene.numerics.scheme != "paper"
        bound = scene.numerics.max_density_deviation
        self.bound = bound if bound and math.isfinite(bound) else None
        self.largest = 0.0

    def __call__(self, rho, stepper, frame) -> None:
        if rho.size == 0:
            return
        compression = float(np.max(rho)) / self.rho0 - 1.0
        expansion = 1.0 - float(np.min(rho)) / self.rho0 if self.carried else 0.0
        deviation = max(compression, expansion)
        self.largest = max(self.largest, deviation)
        if self.bound is None or not deviation > self.bound:
            return
        where = f"at t = {stepper.time:.6g} s (frame {frame})"
        switch_off = "numerics.max_density_deviation = 0 to switch this check off"
        if compression >= expansion:
            message = (
                f"fluid density rho/rho0 - 1 reached {compression:.3g} {where}, above "
                f"numerics.max_density_deviation = {self.bound:g}: c_s = {self.c_s:g} m/s is "
                f"too small for this flow's speeds (|v|max = {stepper.vmax:.3g} m/s) and "
                "pressures; expected fluid.c_s of at least 10 x the largest speed "
                f"(sqrt(2 g H) for a column of height H), or {switch_off}")
        else:
            message = (
                f"fluid density rho/rho0 fell to {1.0 - expansion:.3g} {where}, below 1 - "
                f"numerics.max_density_deviation = {1.0 - self.bound:g}: the density that "
                f"numerics.scheme = \"{stepper.scheme}\" carries (continuity) has drifted "
                "where the flow stretches at a free surface (a falling jet, a thin tongue); "
                f"expected numerics.scheme = \"paper\" (summation density) here, or {switch_off}")
        raise SimulationError(message, stepper.step_count, stepper.time)


def _scatter(ids, values, shape):
    out = np.full(shape, np.nan, dtype=values.dtype)
    out[ids] = values
    return out


def _copy_frames(path, writer):
    """Copy every frame of the history at ``path`` into ``writer`` (more particles, the
    extra ones missing), one frame at a time."""
    import netCDF4

    from .core import layout, schema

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
            x = _scatter(old, frame.position, (n, dim))
            v = _scatter(old, frame.velocity, (n, dim))
            rho = _scatter(old, frame.density, (n,))
            p = _scatter(old, frame.pressure, (n,))
            energy = frame.energy if writer.energy else None
            writer.write_frame(frame.time, x, v, rho, p, exists=exists, energy=energy)


class _SigintLatch:
    """Ctrl-C recorded by a signal handler: raised at once while ``immediate`` (start-up),
    and by :meth:`check` between steps once :meth:`hold` is called."""

    def __init__(self):
        self.caught = False
        self.immediate = True

    def __call__(self, signum, frame):
        self.caught = True
        if self.immediate:
            raise KeyboardInterrupt

    def hold(self):
        """From now on Ctrl-C is only recorded, and raised by :meth:`check`."""
        self.immediate = False

    def check(self):
        if self.caught:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _sigint_latch():
    """Catch Ctrl-C for the whole run; the loop raises it between steps.

    During start-up (building, compiling) the latch raises at once, like Python's own
    handler, and remembers it: an interrupt that lands in a ctypes callback of numba's
    compiler (llvmlite's object cache) is printed as "Exception ignored" and lost, and the
    run would go on; :meth:`_SigintLatch.check` after start-up raises it again. From the
    first step on (:meth:`_SigintLatch.hold`) it only records: an interrupt that lands
    inside numba-compiled code (which can call back into Python, e.g. to unpickle a
    constant) surfaces as a SystemError rather than a KeyboardInterrupt, and one inside a
    frame write would leave half a frame. Raised from :meth:`_SigintLatch.check` after a
    step or a frame, every Ctrl-C is clean; it costs at most one step of latency. Outside
    the main thread (where signal handlers cannot be set) the latch never fires and Ctrl-C
    behaves as usual.
    """
    latch = _SigintLatch()
    if threading.current_thread() is not threading.main_thread():
        yield latch
        return
    previous = signal.signal(signal.SIGINT, latch)
    previous_hook = sys.unraisablehook

    def quiet_interrupt(unraisable):
        # The swallowed interrupt the latch remembers: no "Exception ignored" traceback.
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            previous_hook(unraisable)

    sys.unraisablehook = quiet_interrupt
    try:
        yield latch
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook


def _progress_bar(progress, scene, end_time):
    """The run's progress over simulated time (:func:`solver.core.progress.progress_bar`):
    a tqdm bar on a terminal; plain lines every 10% or 30 s when stderr is a log (a CI job,
    a batch system), where a carriage-return bar would pile hundreds of updates on one
    line; None with ``--no-progress``."""
    if not progress:
        return None
    from .core.progress import progress_bar

    return progress_bar(end_time, scene.name, "s(sim)", value_format="{:.4g}",
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} s "
                                   "[{elapsed}<{remaining}] {postfix}",
                        mininterval=0.5)
