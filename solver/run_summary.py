"""What a run did: its summary (:class:`RunSummary`), made however the run ends
(:class:`Report`), and the words that say where its frames are."""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict, dataclass, field

from .core.output_guard import atomic_output, disk_full_error
from .integrator import SimulationError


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


class Report:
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
        where = frames_left(output.frames_written, destination)
        if kind is not None and issubclass(kind, KeyboardInterrupt):
            loop.status = "interrupted"
            loop.message = (f"interrupted at step {loop.stepper.step_count}, t = "
                            f"{loop.stepper.time:.6g} s; {where}")
        elif exc is not None and not isinstance(exc, SimulationError):
            loop.status = "failed"
            cause = disk_full_error(exc, destination.out) or exc
            stopped = f"stopped: {' '.join(str(cause).split())}; {where}"
            loop.message = join_message(loop.message, stopped)
        elif destination.kept is not None:  # unstable
            loop.message = join_message(loop.message, where)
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


def frames_left(frames, destination) -> str:
    """Where a run that stopped left its frames, and what became of the old ``out``."""
    out, kept = destination.out, destination.kept
    if not frames:
        return f"no frame written, {out} untouched"
    if kept is not None:
        return (f"{frames} frames in {kept}; {out}, which it was to overwrite, is kept as "
                "it was (the rerun did not complete)")
    return f"{frames} frames in {out}"


def join_message(message: str, more: str) -> str:
    """``message`` and ``more`` joined by "; " (either may be empty)."""
    if not more:
        return message
    return f"{message}; {more}" if message else more
