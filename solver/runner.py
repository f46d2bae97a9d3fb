"""Run a scene: build its particles, step them, write the history, report a summary.

A run is a sequence of stages, like the step itself: the stepper's (density, forces,
integration, ...), and around them the stages the scene declares
(:func:`~solver.run_setup.run_stages`: the inlet's injection and closing, tracer seeding),
which the loop calls at fixed points (before the first evaluation, after each step, at
each stop time, at the end).

One concern per module: this one checks a run before any work (:func:`check_run`), runs
it (:func:`run`) and makes the backend's stepper (:func:`make_stepper`);
:mod:`~solver.run_setup` (the particle table, the stages, the threads),
:mod:`~solver.run_loop` (the frame loop), :mod:`~solver.run_output` (the history file),
:mod:`~solver.run_attributes` (its global attributes), :mod:`~solver.run_energy` (the
energy budget), :mod:`~solver.run_stability` (the density check, the Mach warning),
:mod:`~solver.run_interrupt` (Ctrl-C) and :mod:`~solver.run_summary` (the summary).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from .core.output_guard import check_outputs, disk_full_error
from .geometry import build_particles
from .integrator import Stepper
from .output_file import OVERWRITE_HINT, Destination
from .preflight import check_size, check_threads
from .resume import check_resumable, read_last_frame, restore, state_attributes
from .run_attributes import history_attributes
from .run_energy import EnergyBudget
from .run_interrupt import sigint_latch
from .run_loop import StepLoop
from .run_output import HistorySpec, Output
from .run_setup import ParticleTable, provisional_output, run_stages, set_threads
from .run_stability import DensityCheck
from .run_summary import Report, RunSummary

#: Names other modules import from here (they live in the run_* modules).
__all__ = ["BACKENDS", "EnergyBudget", "HistorySpec", "RunOptions", "RunSummary", "check_run",
           "history_attributes", "make_stepper", "run", "run_stages"]

#: The backends a run may name: the CPU (its symmetric passes visit each fluid pair once),
#: ``"cpu-gather"`` (the CPU running the CUDA backend's per-particle gathers: the
#: device's bits for every scheme, at about twice the pair work; for checking a GPU run or
#: a new pair term against the CPU, :mod:`solver.backends.cpu_gather`) and the CUDA GPU.
BACKENDS = ("cpu", "cpu-gather", "cuda")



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
    (:func:`~solver.run_setup.run_stages`: an inlet, tracer seeding); a scene without them
    runs none of their code.

    Parameters
    ----------
    scene : solver.scene.Scene or str
        A scene object, a bundled scene name or a path to a scene TOML file.
    out : path
        The history file to write. It is written beside ``out`` and put in place when the
        run ends, however it ends (:mod:`solver.output_file`); a run that ends before its
        first frame leaves no file.
    backend : {"cpu", "cpu-gather", "cuda"}
        Where to compute (:data:`BACKENDS`). ``"cuda"`` needs an NVIDIA GPU and numba-cuda
        (or the CUDA simulator, ``NUMBA_ENABLE_CUDASIM=1``) and fails at once without them.
        ``"cpu-gather"`` runs the GPU's gathers on the CPU: the CUDA simulator's results
        bit for bit, about half the CPU's speed.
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

    Ctrl-C is caught by a latch (:func:`sigint_latch`) from the start: during start-up
    it still interrupts at once, and is also remembered, so that one swallowed on its way
    (an interrupt inside a callback from compiled code is only printed as "Exception
    ignored") stops the run right after start-up instead of being lost; from the first
    step on it is raised between steps.
    """
    wall0 = time.perf_counter()
    nthreads = set_threads(options.threads)
    with sigint_latch() as interrupted:
        stepper, table, stages = _start(scene, options.backend)
        resumed_at = None
        if options.resume:
            frame = read_last_frame(destination.out)
            restore(stepper, table, frame, stages)
            resumed_at = frame.time
        interrupted.hold()
        interrupted.check()
        compile_seconds = time.perf_counter() - wall0
        loop = StepLoop(scene, stepper, stages, options.progress)
        if resumed_at is not None:
            loop.message = f"resumed from t = {resumed_at:.6g} s (step {stepper.step_count})"
        output = Output(destination, table, HistorySpec(
            scene.dimension, history_attributes(scene, stepper),
            f"SPH particle history of scene {scene.name}", layout=scene.output.layout,
            provisional=provisional_output(stages, resumed_at), density_check=DensityCheck(scene),
            resume_from=destination.out if options.resume else None,
            state_attributes=lambda s: state_attributes(s, stages),
            energy=EnergyBudget.of(scene, stepper)))
        # The latch outlives the output, so a Ctrl-C cannot land between closing the
        # temporary file and putting it in place.
        report = Report(loop, output, options, (wall0, compile_seconds, nthreads))
        with report, output:
            loop.run(output, interrupted, resumed_at)
    return report.summary


def _start(scene, backend):
    """Particles, stepper, particle table and stages, and the first evaluation (where numba
    compiles). A Ctrl-C inside compiled code surfaces as a SystemError: it is raised as
    the KeyboardInterrupt it was."""
    try:
        particles = build_particles(scene)
        stepper = make_stepper(scene, particles, backend)
        table = ParticleTable(particles)
        stages = run_stages(scene, particles, table)
        for stage in stages:
            stage.prepare(stepper, table)
        stepper.initialise()
    except SystemError as err:
        if isinstance(err.__context__ or err.__cause__, KeyboardInterrupt):
            raise KeyboardInterrupt from err
        raise
    return stepper, table, stages


def make_stepper(scene, particles, backend: str = "cpu"):
    """The :class:`~solver.integrator.Stepper` of ``backend``, over its
    :class:`~solver.backends.ops.StepperOps` (host arrays, or a CUDA device's).

    Both expose the same interface (``initialise``, ``step``, ``refresh_density``,
    ``frame``, ``counts``, ``timers``, ``kernel``, ``ids``, ``time``, ``step_count``,
    ``list_builds``). Asking for CUDA where it cannot run raises at once; nothing falls back.
    """
    if backend in BACKENDS:
        return Stepper(scene, particles, backend)
    raise ValueError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
