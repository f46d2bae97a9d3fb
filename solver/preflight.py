"""Checks before a run allocates anything: its size against this machine, its step count
and its threads (its output files: :func:`solver.core.output_guard.check_outputs`).

A scene can be valid key by key and still be impossible here: a spacing that needs
terabytes, an output interval that asks for billions of frames, a fixed ``numerics.dt`` that
would step for centuries. These checks estimate the run from the scene alone (no particle is
made) and refuse it with a :class:`~solver.scene.SceneError` naming the key to change.

The limits (module constants, documented in the messages):

* memory: the estimate of :mod:`solver.memory_estimate` (an upper bound of the run's peak
  resident memory, measured: docs/performance.md, *Memory estimate*) must fit in the
  memory available now (``MemAvailable`` of /proc/meminfo); a run that does not is refused
  with the finest spacing that fits (:func:`finest_spacing`);
* particles: below 2**31 (the neighbour list stores int32 rows);
* frames: ``end_time / output_interval + 1`` at most :data:`MAX_FRAMES`, and the history
  (frames x particles x values) must fit on the output's disk;
* steps: ``end_time / dt`` (the fixed ``numerics.dt``, or the largest adaptive step
  ``cfl h / c_s``) at most :data:`MAX_STEPS_WITHOUT_CAP` unless ``numerics.max_steps`` caps
  the run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from .memory_estimate import BYTES_PER_CELL, bytes_per_particle, cell_count, memory_bytes
from .scene import SceneError, lattice_count

#: Most frames a history may hold.
MAX_FRAMES = 1_000_000
#: Most steps a run may need when ``numerics.max_steps`` does not cap it.
MAX_STEPS_WITHOUT_CAP = 100_000_000
#: The neighbour list stores particle rows as int32.
MAX_PARTICLES = 2**31 - 1


@dataclass(frozen=True)
class RunSize:
    """What a scene will allocate, estimated from its keys (upper bounds)."""

    particles: float  # floats: an absurd scene's counts may be inf
    cells: float
    frames: float
    steps: float
    memory_bytes: float
    history_bytes: float


def estimate(scene) -> RunSize:
    """The size of a run of ``scene``, without making a particle."""
    inlet = _inlet_count(scene)
    fluid = float(_fluid_count(scene)) + inlet  # inlet particles become fluid
    particles = fluid + float(_wall_count(scene))
    if scene.tracers is not None:
        particles += fluid  # at most one tracer per fluid particle
    h = scene.smoothing_length
    cells = cell_count(scene)
    frames = scene.end_time / scene.output_interval + 1.0
    dt = scene.numerics.dt or scene.numerics.cfl * h / scene.fluid.c_s
    steps = scene.end_time / dt
    memory = memory_bytes(scene, (particles, fluid, cells, frames))
    item = 4 if scene.numerics.precision == "float32" else 8
    history = frames * particles * (2 * scene.dimension + 3) * item
    return RunSize(particles, cells, frames, steps, memory, history)


def _fluid_count(scene) -> int:
    dx = scene.spacing
    return sum(math.prod(lattice_count(hi - lo, dx) for lo, hi in zip(b.lower, b.upper))
               for b in scene.blocks)


def _wall_count(scene) -> int:
    """The layered box of each wall minus its inner box (overlaps counted twice)."""
    dx, total = scene.spacing, 0
    for w in scene.walls:
        inner = [lattice_count(hi - lo, dx) for lo, hi in zip(w.lower, w.upper)]
        outer = [n + w.layers * sum(f[1] == "xyz"[d] for f in w.faces)
                 for d, n in enumerate(inner)]
        total += math.prod(outer) - math.prod(inner)
    return total


def _inlet_count(scene) -> float:
    """Layers x particles per layer of the inlet (:class:`solver.inlet.Inlet`), bounded."""
    spec, dx = scene.inlet, scene.spacing
    if spec is None:
        return 0.0
    per_layer = (spec.diameter / dx + 1.0) ** (scene.dimension - 1)
    if spec.close_level is not None:
        wall, dim = scene.walls[0], scene.dimension
        volume = spec.close_level * math.prod(wall.upper[d] - wall.lower[d] for d in range(dim))
        return per_layer * 8.0 + volume / dx**dim + 1.0
    until = min(spec.close_time or math.inf, scene.end_time)
    return per_layer * (9.0 + spec.speed * until / dx)


def check_size(scene, out=None) -> RunSize:
    """Refuse a run that cannot fit this machine or would never end (module docstring)."""
    size = estimate(scene)
    where = _where(scene)
    _check_particles(scene, size, where)
    _check_frames(scene, size, where, out)
    _check_steps(scene, size, where)
    return size


def _where(scene) -> str:
    """The scene as its error messages name it (:mod:`solver.scene.errors`)."""
    if scene.source.startswith("bundled:"):
        return f"{scene.source[len('bundled:'):]}.toml"
    return scene.source or scene.name


def _problem(where, key, message) -> SceneError:
    return SceneError(f"{where}: '{key}': {message}")


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def _check_particles(scene, size: RunSize, where) -> None:
    if size.particles > MAX_PARTICLES:
        raise _problem(where, "spacing", f"{scene.spacing!r} gives about {size.particles:.3g} "
                       f"particles, more than the solver's limit {MAX_PARTICLES:.3g}: "
                       "expected a larger spacing")
    available = _available_memory()
    if size.memory_bytes <= available:
        return
    fits = finest_spacing(scene, available)
    larger = (f"spacing >= {fits!r} (the finest that fits: --set spacing={fits!r})"
              if fits is not None else None)
    need = (f"needing about {_gib(size.memory_bytes)} of memory at its peak "
            f"(solver.memory_estimate); {_gib(available)} are available")
    if size.cells * BYTES_PER_CELL < float(size.particles) * bytes_per_particle(scene):
        hint = f"expected {larger}" if larger else "no spacing fits: expected more free memory"
        raise _problem(where, "spacing", f"{scene.spacing!r} gives about {size.particles:.3g} "
                       f"particles, {need}: {hint}")
    raise _problem(where, "domain", f"the domain at spacing {scene.spacing!r} needs "
                   f"{size.cells:.3g} neighbour-search cells, {need}: expected a smaller "
                   "domain (domain.lower/upper)" + (f" or {larger}" if larger else ""))


def finest_spacing(scene, available: float) -> float | None:
    """The smallest ``spacing`` whose estimated memory fits in ``available`` bytes, the
    scene otherwise unchanged: rounded up to 3 significant digits, or, with a periodic
    axis, to a divisor of its length; None if none fits (the baseline alone is larger).
    The estimate falls as the spacing grows (fewer particles, fewer and larger cells), so
    a bisection on it finds the boundary."""
    def fits(spacing):
        trial = dataclasses.replace(scene, spacing=spacing)
        return estimate(trial).memory_bytes <= available

    lo = hi = float(scene.spacing)
    for _ in range(64):  # grow until it fits: a few doublings
        lo, hi = hi, 2.0 * hi
        if fits(hi):
            break
    else:
        return None
    for _ in range(48):  # the boundary within 2**-48 of the bracket
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    if any(scene.domain.periodic):
        return _periodic_spacing(scene, hi, fits)
    return _round_up_fitting(hi, fits)


def _periodic_spacing(scene, spacing: float, fits) -> float | None:
    """The smallest spacing >= ``spacing`` that divides every periodic length (a block
    that fills a periodic axis needs it: :mod:`solver.scene.checks`) and fits."""
    dom = scene.domain
    lengths = [hi - lo for lo, hi, p in zip(dom.lower, dom.upper, dom.periodic) if p]
    first = math.floor(lengths[0] / spacing * (1.0 + 1e-12))
    for n in range(first, max(0, first - 10_000), -1):
        dx = lengths[0] / n
        if all(abs(x / dx - round(x / dx)) <= 1e-9 * x / dx for x in lengths) and fits(dx):
            return dx
    return None


def _round_up_fitting(spacing: float, fits) -> float:
    """``spacing`` rounded up to 3 significant digits, stepped up until it fits (the
    lattice counts jump at some spacings)."""
    unit = 10.0 ** (math.floor(math.log10(spacing)) - 2)
    steps = math.ceil(spacing / unit - 1e-9)
    while not fits(float(f"{steps * unit:.3g}")):
        steps += 1
    return float(f"{steps * unit:.3g}")


def _check_frames(scene, size: RunSize, where, out) -> None:
    if size.frames > MAX_FRAMES:
        count = f"{size.frames:.3g}" if math.isfinite(size.frames) else "over 1e308"
        raise _problem(where, "output_interval", f"{scene.output_interval!r} s to end_time "
                       f"{scene.end_time!r} s asks for {count} frames, more than "
                       f"{MAX_FRAMES:,}: expected a larger output_interval (or a shorter "
                       "end_time)")
    if out is None:
        return
    free = shutil.disk_usage(_existing_folder(Path(out).parent)).free
    if size.history_bytes > free:
        raise _problem(where, "output_interval", f"{size.frames:.3g} frames of "
                       f"{size.particles:,.0f} particles make a history of about "
                       f"{_gib(size.history_bytes)}; {_gib(free)} are free for {out}: "
                       "expected a larger output_interval (or a larger spacing)")


def _check_steps(scene, size: RunSize, where) -> None:
    nm = scene.numerics
    if nm.max_steps is not None or size.steps <= MAX_STEPS_WITHOUT_CAP:
        return
    if nm.dt is not None:
        what, key = f"the fixed numerics.dt = {nm.dt!r} s", "numerics.dt"
        hint = "a larger numerics.dt (or none: adaptive steps)"
    else:
        what, key = "the largest stable step cfl h / c_s", "end_time"
        hint = "a shorter end_time"
    raise _problem(where, key, f"{what} needs about {size.steps:.3g} steps to end_time "
                   f"{scene.end_time!r} s, more than {MAX_STEPS_WITHOUT_CAP:.0e} without a "
                   f"cap: expected {hint}, or numerics.max_steps set to the steps you mean "
                   "to run")


def _available_memory() -> float:
    """The memory a new run can take without swapping: ``MemAvailable`` of /proc/meminfo
    (free memory plus the page cache the kernel can drop), else psutil's, else the
    physical memory."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024  # in kB
    except OSError:
        pass
    try:
        import psutil

        return float(psutil.virtual_memory().available)
    except Exception:  # noqa: BLE001 - no psutil: the physical memory
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def _existing_folder(folder: Path) -> Path:
    folder = folder.absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def check_threads(threads) -> None:
    """``threads``: None (numba's default) or an integer from 1 to numba's maximum."""
    if threads is None:
        return
    import numba

    top = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= top:
        raise ValueError(f"--threads {threads!r}: expected an integer from 1 to {top} "
                         "(this machine's cores, or NUMBA_NUM_THREADS)")
