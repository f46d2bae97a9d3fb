"""The loop of a run: step to each stop, run the scene's stages there, write the frames,
and keep what the summary reports (:class:`StepLoop`)."""

from __future__ import annotations

import math
import time
import warnings

from .integrator import SimulationError
from .run_stability import mach_warning
from .run_summary import RunSummary, join_message


def schedule(scene, stages) -> tuple[list[float], set[float]]:
    """(stops, frame times): steps land exactly on every frame time and stage stop time."""
    end_time, interval = scene.end_time, scene.output_interval
    n_frames = math.floor(end_time / interval * (1 + 1e-12)) + 1
    frame_times = [k * interval for k in range(n_frames)]
    if end_time - frame_times[-1] > 1e-9 * end_time:
        frame_times.append(end_time)
    stage_times = {t for stage in stages for t in stage.stop_times if t > 0.0}
    return sorted(set(frame_times[1:]) | stage_times), set(frame_times)


class StepLoop:
    """The loop of a run: step to each stop, run the stages, write the frames, and keep
    what the summary reports (status, message, dt range, particle-steps, progress bar)."""

    def __init__(self, scene, stepper, stages, progress):
        self.scene, self.stepper, self.stages = scene, stepper, stages
        self.stops, self.frame_times = schedule(scene, stages)
        self.status, self.message = "completed", ""
        self.dt_min, self.dt_max = math.inf, 0.0
        self.particle_steps = 0
        self.last_written_step = 0
        self.mach_warned = False
        self.bar = progress_bar(progress, scene, scene.end_time)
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
                self.message = join_message(self.message,
                                            f"stopped at numerics.max_steps = {max_steps}")
                break
        for stage in self.stages:
            self.message = join_message(self.message, stage.report(output))

    def _write(self, output) -> None:
        """A frame, checked (:class:`~solver.run_stability.DensityCheck`): a failed check
        ends the run unstable, its history ending at the last good frame."""
        try:
            output.write(self.stepper)
        except SimulationError as err:
            self.status, self.message = "unstable", join_message(self.message, str(err))
            raise

    def _step_to(self, t_next, output, interrupted) -> None:
        stepper = self.stepper
        while stepper.time < t_next - 1e-12 * max(1.0, t_next):
            try:
                dt = stepper.step(t_next)
            except SimulationError as err:
                self.status, self.message = "unstable", join_message(self.message, str(err))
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
        """Warn once when the flow passes Mach 0.1 (:func:`~solver.run_stability.mach_warning`)."""
        if self.mach_warned:
            return
        text = mach_warning(self.scene.fluid.c_s, self.stepper)
        if text:
            self.mach_warned = True
            warnings.warn(text, RuntimeWarning, stacklevel=2)
            self.message = join_message(self.message, f"warning: {text}")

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


def progress_bar(progress, scene, end_time):
    """The run's progress over simulated time (:func:`solver.core.progress.progress_bar`):
    a tqdm bar on a terminal; plain lines every 10% or 30 s when stderr is a log (a CI job,
    a batch system), where a carriage-return bar would pile hundreds of updates on one
    line; None with ``--no-progress``."""
    if not progress:
        return None
    from .core import progress as reporting

    return reporting.progress_bar(end_time, scene.name, "s(sim)", value_format="{:.4g}",
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} s "
                                   "[{elapsed}<{remaining}] {postfix}",
                        mininterval=0.5)
