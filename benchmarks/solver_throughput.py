"""Solver time to solution on the 3D dam break, beside PySPH (issues 16 and 29).

Run by hand (not a test)::

    python benchmarks/solver_throughput.py --pysph .baselines/pysph-venv/bin/python \
        --repeat 2 --json throughput.json          # the headline, ~22k fluid, t = 0-0.25 s
    python benchmarks/solver_throughput.py --pysph .baselines/pysph-venv/bin/python \
        --end-time 1                                # the longer window, to t = 1 s
    python benchmarks/solver_throughput.py --set numerics.cfl=0.25 \
        --set numerics.force_factor=0.25            # ours at the previous time-step factors
    python benchmarks/solver_throughput.py --fluid 3000 --end-time 0.02 --no-accuracy  # quick
    python benchmarks/solver_throughput.py --protocol rest --steps 100    # from rest

**The headline is simulated seconds per wall second** (the simulated time over the stepping
seconds): what a user waits for, since a smaller time step raises the particle-steps per
second without bringing the answer sooner. Beside it, fluid particle-steps/s, the steps and
the time-step limit that bound each of them (:meth:`solver.integrator.Stepper.dt_limits`).
Each code runs at the same fluid count in two **settings** (``--settings``):

- ``defaults``: each at its own defaults, neighbour count included: ours the scene's 55,
  PySPH's h = 1.3 dx (about 74 on a lattice); each its own time-step rule (ours adaptive,
  :class:`solver.scene.model.Numerics`; PySPH's dam_break_3d a fixed 0.25 h / (1.1 c0));
- ``matched``: ``--neighbours`` (80) for both, PySPH's ``--hdx`` set to match
  (:func:`solver_throughput_pysph.pysph_hdx_for`).

**The accuracy each setting reaches** (``--no-accuracy`` skips it): a 2D companion run of
the same settings, the Martin & Moyce (1952) n^2 = 2 dam break at the 3D run's a / dx and
h / dx (:func:`neighbours_2d`), to T = t sqrt(2 g / a) = 3.4 (t = 0.77 s, past the last
points of their Tables 2 and 6), its front (max |dZ| [a]) and residual column height (max
|dH| [2a]) against their tables, as benchmarks/dam_break_front.py measures them: ours is
``dam_break_2d`` with the 3D scene's numerics (scheme, time-step factors, alpha, XSPH,
precision); PySPH's is its own 2D example (``pysph.examples.dam_break_2d``, WCSPH, alpha 0.1,
an adaptive step; its example's particles take h and mass from its module's dx, which
:func:`solver_throughput_pysph.run_pysph_2d` sets from ``--dx``). The two codes' 3D scenes
differ (ours a 1 x 1 x 2 m column at c_s = 63 m/s, PySPH's 1.228 x 1 x 0.55 m at
c0 = 10 sqrt(2 g 0.55)); the 2D companions are both Martin & Moyce's column.

Protocols (``--protocol``):

- ``developing`` (default): ``dam_break_3d`` from t = 0 to ``--end-time`` (0.25 s): the
  column collapses and the surge runs along the floor, so particles leave their cells,
  the neighbour list is rebuilt (and the particles re-sorted) every few steps and the
  adaptive step shrinks as the flow speeds up: what a real run pays.
- ``rest``: ``--steps`` steps from rest (the column barely moves; the list is almost never
  rebuilt; ``--rebuild-every-step`` rebuilds it every step, the worst case).

The size: about ``--fluid`` (22,000) fluid particles, the spacing chosen for that fluid
count (the column is 1 x 1 x 2 m: N_fluid = 2 / dx^3, :func:`spacing_for`), float64
(``--precision float64 float32`` adds float32), ``--threads`` 2. The scene's walls
(3 layers; about 3.8 wall particles per fluid particle at this size) are in the run.

Each run is a child process, so its peak memory (``ru_maxrss``) is its own. The child first
steps a tiny copy of the scene, so every compiled function is compiled (or loaded from
numba's cache) before the measured run; then it builds the measured scene, initialises it
(the first list build and evaluation, reported as set-up, not timed) and times the steps.
No frame is written while stepping (the steps are not cut at output times); the output
cost is measured after, apart.

Measures, per run:

- **simulated seconds per wall second** (the headline) and **fluid particle-steps/s**
  (fluid particles x steps / stepping seconds;
  walls do not count, as their number per fluid particle differs between scenes and codes),
  and total particle-steps/s beside it;
- **pair visits per second per sweep**. A sweep is one pass of a pair loop over the
  neighbour list; one evaluation of the right-hand side has three (density: the fluid
  rows; walls: the wall rows, which list their fluid neighbours; forces: the fluid rows)
  and a step has two evaluations. The visits are counted exactly in every evaluation (a
  compiled count over the list actually used, outside the timed stages; its time is taken
  off the stepping seconds): *list entries*, which each sweep reads, the Verlet skin
  (``solver.core.neighbours.VERLET_SKIN`` h beyond the 2h support) included, and *pairs within the support*, which do the
  work, counted per particle as a gather delivers them (the CPU's symmetric passes read a
  half list, each fluid pair once, and do both particles' share of it; the list entries
  are those they read, the pairs are the full list's). Each sweep's rate is its visits
  over the seconds of its own stage
  (``Stepper.timers``); the step's is all visits over the stepping seconds;
- against the **physical limit** of the cores (``--limit``, 1e9 pair evaluations/s on 2
  cores: a force pair is ~60 flops; 2 AVX2 cores at ~2.45 GHz with 2 FMA units of 4
  doubles do 2 x 2.45e9 x 16 = 78 Gflop/s, so ~1.3e9 such pairs/s at peak, ~1e9 with a
  realistic share of it, ignoring memory: an order of magnitude, not a bound to meet);
- steps taken, list rebuilds, simulated seconds per wall second, peak memory (RSS), set-up
  time, and the **stage shares**: each stage's seconds (``Stepper.timers.seconds``) over
  the stepping seconds, and what no stage timer covers ("untimed": the time-step choice,
  the list staleness test, Python between stages);
- the **output cost**: a history written as the runner writes it (a
  :class:`solver.core.history.HistoryWriter` with the runner's attributes, layout and static
  kinds; per frame ``refresh_density``, ``frame()``, attributes, ``write_frame``, which
  syncs), ``--frames`` frames one step apart after the measured run; the median time of a
  frame after the first (the first also writes the static walls) as a share of the
  stepping between two frames at the scene's own output interval (0.02 s: steps per
  interval from the run's mean dt). Target: <= 5%.

With ``--pysph PYTHON`` (a PySPH 1.0b2 venv, benchmarks/baselines/pysph_setup.sh) PySPH's own
dam_break_3d runs in the same session at about the same fluid count (``--pysph-dx``,
default from the fluid count: 0.03 gives 23,760), ``--openmp`` with OMP_NUM_THREADS =
``--threads``, with the same protocol (``--max-steps`` from rest, ``--tf`` for the
developing flow), float64; runs are interleaved (ours, PySPH, ours, PySPH with
``--repeat 2``, each setting in turn), and the ratios of our simulated seconds per wall
second and of our fluid particle-steps/s to PySPH's in the same setting and repetition are
reported for each repetition. PySPH's dam break has about one wall particle per fluid
particle.

The load average (``uptime``) is printed before and after: the machine may be shared, and
every rate moves with it. ``--json FILE`` writes every number.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from solver.scene import parse_override

sys.path.insert(0, str(Path(__file__).resolve().parent))
from solver_throughput_pysph import pysph_dx_for, pysph_hdx_for, run_pysph

#: Pair evaluations per second these 2 cores could do at best (see the module docstring).
PAIR_LIMIT = 1e9

SWEEPS = ("density", "walls", "forces")


def spacing_for(n_fluid_target: float) -> float:
    # dam_break_3d's fluid column is a x a x 2a with a = 1 m: N_fluid = 2 / dx^3.
    return (2.0 / n_fluid_target) ** (1.0 / 3.0)


# ---- counting the pair visits ------------------------------------------------------------
@numba.njit(cache=True, parallel=True)
def _visits(position, kind, nbr, count, support2, periodic, length, half):
    """(fluid-row entries, pairs within the support, of those entries within the support,
    wall-row entries, within) of a list:
    what the density and force sweeps (fluid rows) and the wall sweep (wall rows) visit.
    The pairs are counted per particle, as a gather delivers them: in a ``half`` list
    (the stepper's for the symmetric passes, each fluid pair in one row) a fluid pair
    within the support counts twice, so that the count, and every rate made of it, is the
    full list's."""
    n, dim = position.shape
    fe = 0
    fw = 0
    fl = 0
    we = 0
    ww = 0
    for a in numba.prange(n):
        ka = kind[a]
        if ka != 0 and ka != 1:
            continue
        inside = 0
        listed = 0
        for j in range(count[a]):
            b = nbr[a, j]
            twice = half and ka == 0 and kind[b] == 0
            r2 = 0.0
            for k in range(dim):
                d = position[a, k] - position[b, k]
                if periodic[k]:
                    d -= length[k] * math.floor(d / length[k] + 0.5)
                r2 += d * d
            if r2 < support2 and r2 > 0.0:
                inside += 2 if twice else 1
                listed += 1
        if ka == 0:
            fe += count[a]
            fw += inside
            fl += listed
        else:
            we += count[a]
            ww += inside
    return fe, fw, fl, we, ww


class VisitCounter:
    """Wraps ``stepper.evaluate``: after each evaluation, counts the list entries and the
    pairs within the support its sweeps visited, on the state it evaluated, with the list it
    used. Its own time (``seconds``) is outside the stage timers and is taken off the
    stepping time by the caller."""

    def __init__(self, stepper):
        self.stepper = stepper
        self.evaluate = stepper.evaluate
        self.support2 = float(stepper.kernel.support) ** 2
        self.totals = np.zeros(5, dtype=np.int64)
        self.evaluations = 0
        self.seconds = 0.0
        stepper.evaluate = self

    def __call__(self, x, v, reuse_list=False):
        self.evaluate(x, v, reuse_list)
        t0 = time.perf_counter()
        s = self.stepper
        self.totals += np.array(_visits(x, s.kind, s._nbr, s._count, self.support2,
                                        s.grid.periodic, s.grid.length, s._half_list),
                                dtype=np.int64)
        self.evaluations += 1
        self.seconds += time.perf_counter() - t0


# ---- the child: one measured run ---------------------------------------------------------
def _scene(spacing, neighbours, precision, end_time, scheme=None, more=None):
    """``dam_break_3d`` at these settings; ``neighbours`` or ``scheme`` None keeps the
    scene's own; ``more`` are further scene values (``--set``)."""
    import solver

    overrides = {"spacing": spacing, "end_time": end_time, "numerics.precision": precision}
    if neighbours is not None:  # None keeps the scene's own (55)
        overrides["neighbours"] = neighbours
    if scheme is not None:
        overrides["numerics.scheme"] = scheme
    return solver.load_scene("dam_break_3d", overrides={**overrides, **(more or {})})


def _warm_up(neighbours, precision, scheme=None, more=None):
    """Step a tiny copy of the scene (about 600 fluid particles), a list rebuild included,
    so that every compiled function of a step is compiled or loaded before the timing."""
    from solver.geometry import build_particles
    from solver.integrator import Stepper

    scene = _scene(0.15, neighbours, precision, 1.0, scheme, more)
    stepper = Stepper(scene, build_particles(scene))
    VisitCounter(stepper)
    stepper.initialise()
    for k in range(3):
        if k == 1:
            stepper._list_origin = None  # a stale list: sort and rebuild
        stepper.step(1.0)
    stepper.refresh_density()
    stepper.frame()


def _output_cost(scene, particles, stepper, frames, step_seconds, mean_dt):
    """Write ``frames`` history frames as the runner does, one step apart (module docstring)."""
    from solver.core.history import HistoryWriter
    from solver.core.schema import STATIC_KINDS
    from solver.runner import history_attributes

    times = []
    with tempfile.TemporaryDirectory(prefix="throughput_history_") as d:
        path = Path(d) / "history.nc"
        writer = HistoryWriter(path, particle_id=np.arange(particles.id.size),
                               mass=np.asarray(particles.mass, dtype=np.float64),
                               kind=particles.kind, dimension=scene.dimension,
                               attrs=history_attributes(scene, stepper),
                               title=f"SPH particle history of scene {scene.name}",
                               layout=scene.output.layout, static_kinds=STATIC_KINDS)
        with writer:
            for k in range(frames + 1):
                if k:
                    stepper.step(stepper.time + 1.0)
                t0 = time.perf_counter()
                stepper.refresh_density()
                _, x, v, rho, p = stepper.frame()
                writer.set_attributes({"resume_step": stepper.step_count,
                                       "resume_vmax": float(stepper.vmax),
                                       "resume_amax": float(stepper.amax)})
                writer.write_frame(stepper.time, x, v, rho, p)
                times.append(time.perf_counter() - t0)
        size = path.stat().st_size
    frame = statistics.median(times[1:]) if len(times) > 1 else times[0]
    steps_per_interval = scene.output_interval / mean_dt
    between = steps_per_interval * step_seconds
    return {"output_interval": scene.output_interval, "layout": scene.output.layout,
            "frames": len(times), "first_frame_seconds": times[0], "frame_seconds": frame,
            "steps_per_interval": steps_per_interval, "stepping_seconds_per_interval": between,
            "share": frame / between, "file_bytes": size}


def one_run(config):
    """Child process: one measured run of ``config``; prints one JSON line."""
    from solver.geometry import build_particles
    from solver.integrator import Stepper

    numba.set_num_threads(config["threads"])
    developing = config["protocol"] == "developing"
    end_time = config["end_time"] if developing else 10.0
    t0 = time.perf_counter()
    _warm_up(config["neighbours"], config["precision"], config.get("scheme"),
             config.get("overrides"))
    warm = time.perf_counter() - t0

    default_interval = _scene(0.05, 55, "float64", 0.8).output_interval
    scene = _scene(config["spacing"], config["neighbours"], config["precision"], end_time,
                   config.get("scheme"), config.get("overrides"))
    particles = build_particles(scene)
    t0 = time.perf_counter()
    stepper = Stepper(scene, particles)
    stepper.initialise()
    setup = time.perf_counter() - t0
    counter = VisitCounter(stepper)
    stepper.timers.reset()
    builds0 = stepper.list_builds
    binding = dict.fromkeys(stepper.dt_limits(), 0)  # which limit set each step's dt
    t0 = time.perf_counter()
    if developing:
        while stepper.time < end_time * (1.0 - 1e-12):
            limits = stepper.dt_limits()
            binding[min(limits, key=limits.get)] += 1
            stepper.step(end_time)
    else:
        for _ in range(config["steps"]):
            if config.get("rebuild_every_step"):
                stepper._list_origin = None  # worst case: sort and rebuild every step
            limits = stepper.dt_limits()
            binding[min(limits, key=limits.get)] += 1
            stepper.step(end_time)
    seconds = time.perf_counter() - t0 - counter.seconds
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    steps, builds = stepper.step_count, stepper.list_builds - builds0
    stage = dict(stepper.timers.seconds)

    n = stepper.ids.size
    fluid = int(np.sum(stepper.kind == 0))
    evals = counter.evaluations
    fe, fw, fl, we, ww = (int(t) for t in counter.totals)
    sweeps = {}
    gathers = (("density", fe, fw), ("continuity", fe, fw), ("walls", we, ww),
               ("forces", fe, fw))
    for name, entries, within in gathers:
        # The carried-density schemes' "density" stage is only their equation of state.
        if name not in stage or (name == "density" and stepper.continuity):
            continue
        sweeps[name] = {
            "entries_per_evaluation": entries / evals, "within_per_evaluation": within / evals,
            "stage_seconds": stage[name],
            "entries_per_second": entries / stage[name],
            "within_per_second": within / stage[name],
            "within_per_second_of_step": within / seconds,
            "limit_ratio": within / stage[name] / config["limit"]}
    all_within = sum(s["within_per_evaluation"] for s in sweeps.values()) * evals
    all_entries = sum(s["entries_per_evaluation"] for s in sweeps.values()) * evals
    result = {
        "code": "ours", "protocol": config["protocol"], "precision": config["precision"],
        "scheme": scene.numerics.scheme, "setting": config.get("setting", ""),
        "cfl": scene.numerics.cfl, "force_factor": scene.numerics.force_factor,
        "dt_binding": binding, "overrides": config.get("overrides") or {}, "threads": config["threads"], "spacing": config["spacing"],
        "smoothing_length": stepper.kernel.h, "neighbours_target": scene.neighbours,
        "particles": n, "fluid": fluid, "walls": n - fluid,
        "mean_neighbours": 1.0 + fw / max(1, evals) / max(1, fluid),  # self included
        "skin_fraction": 1.0 - fl / max(1, fe),
        "half_list": bool(stepper._half_list),
        "steps": steps, "evaluations": evals, "list_builds": builds,
        "simulated_seconds": stepper.time, "mean_dt": stepper.time / steps,
        "seconds": seconds, "counting_seconds": counter.seconds, "setup_seconds": setup,
        "warm_up_seconds": warm,
        "fluid_particle_steps_per_second": fluid * steps / seconds,
        "particle_steps_per_second": n * steps / seconds,
        "simulated_per_wall_second": stepper.time / seconds,
        "sweeps_per_evaluation": len(sweeps), "sweeps": sweeps,
        "pair_visits_per_second": all_entries / seconds,
        "pairs_within_per_second": all_within / seconds,
        "limit": config["limit"],
        "limit_ratio": all_within / seconds / config["limit"],
        "peak_rss_mib": peak,
        "stage_seconds": stage,
        "stage_share": {**{k: v / seconds for k, v in stage.items()},
                        "untimed": max(0.0, 1.0 - sum(stage.values()) / seconds)},
    }
    # Output at the default scene's interval (the measured scene keeps it: only end_time,
    # spacing, neighbours and precision are overridden).
    assert scene.output_interval == default_interval
    try:
        result["output"] = _output_cost(scene, particles, stepper, config["frames"],
                                        seconds / steps, stepper.time / steps)
    except Exception as err:  # noqa: BLE001 (the writer is changing: keep the run's numbers)
        result["output"] = {"error": f"{type(err).__name__}: {err}"}
    result["peak_rss_mib_with_output"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # The keys the previous child printed (benchmarks/speed_accuracy_cases.py reads them).
    result["pair_interactions_per_second"] = result["pairs_within_per_second"]
    result["list_builds_per_step"] = builds / steps
    print(json.dumps(result))


def run_child(config):
    cmd = [sys.executable, __file__, "--child-config", json.dumps(config)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"child failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# ---- the accuracy of a setting: the 2D companion runs --------------------------------------
#: The 2D companions run to T = t sqrt(2 g / a) = 3.4 (a = 1 m), past the last point of
#: Martin & Moyce's Table 2 (T = 3.33) and Table 6 (tau = t sqrt(g / a) = 2.4).
COMPANION_END = 0.77


def neighbours_2d(neighbours_3d: float) -> float:
    """The 2D count of the same h / dx as ``neighbours_3d`` in 3D (both on a lattice:
    :func:`solver.core.kernels.smoothing_length`): pi (2h/dx)^2 with
    2h/dx = (3 N / 4 pi)^(1/3)."""
    return math.pi * (3.0 * neighbours_3d / (4.0 * math.pi)) ** (2.0 / 3.0)


def _miss(t, Z, H):
    from dam_break_front import (FRONT_TABLE, HEIGHT_TABLE, front_miss, height_miss,
                                 read_reference)

    front = front_miss(t, Z, read_reference(FRONT_TABLE))
    return {"front_max": front["max"], "front_rms": front["rms"],
            "surge_speed_ratio": front["speed_ratio"],
            "height_max": height_miss(t, H, read_reference(HEIGHT_TABLE))}


def ours_companion(r, threads, end_time=COMPANION_END):
    """Our 2D dam break at the measured run's a / dx, h / dx and numerics (scheme, time-step
    factors, viscosity, XSPH, precision) to :data:`COMPANION_END`: its front and residual
    height against Martin & Moyce (benchmarks/dam_break_front.py's measures)."""
    import warnings

    import solver
    from flowstruct import open_history

    nm = _scene(r["spacing"], r["neighbours_target"], r["precision"], 1.0, r["scheme"],
                r.get("overrides")).numerics
    keys = ("scheme", "cfl", "force_factor", "viscous_factor", "alpha", "beta", "xsph_eps",
            "precision")
    scene = solver.load_scene("dam_break_2d", spacing=r["spacing"],
                              neighbours=neighbours_2d(r["neighbours_target"]),
                              end_time=end_time, output_interval=0.01,
                              **{f"numerics.{k}": getattr(nm, k) for k in keys})
    with tempfile.TemporaryDirectory(prefix="throughput_2d_") as d:
        out = Path(d) / "db2d.nc"
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"\|v\|max")
            summary = solver.run(scene, out, progress=False, threads=threads)
        with open_history(out) as ds:
            fluid = ds.kind.values == 0
            x, y = ds.position.values[:, fluid, 0], ds.position.values[:, fluid, 1]
            t = ds.time.values
    half = 0.5 * scene.spacing
    Z = x.max(axis=1) + half
    H = (np.where(x < 0.1, y, -np.inf).max(axis=1) + half) / 2.0
    return {"code": "ours", "a_over_dx": 1.0 / scene.spacing, "neighbours": scene.neighbours,
            "steps": summary.steps, **_miss(t, Z, H)}


def pysph_companion(python, p, threads, end_time=COMPANION_END):
    """PySPH's 2D dam break (its own scheme and time step) at the 3D run's dx and hdx to
    :data:`COMPANION_END`, measured as ours (:func:`run_pysph_2d`)."""
    from solver_throughput_pysph import run_pysph_2d

    run = run_pysph_2d(python, p["dx"], p["hdx"], end_time, threads)
    return {"code": "pysph", "a_over_dx": 1.0 / p["dx"], "hdx": p["hdx"],
            **_miss(run["t"], run["Z"], run["H"])}


# ---- the report ------------------------------------------------------------------------
def _uptime():
    try:
        text = subprocess.run(["uptime"], capture_output=True, text=True,
                              check=False).stdout.strip()
    except OSError:
        text = ""
    return {"uptime": text, "loadavg": list(os.getloadavg())}


def print_ours(r):
    out = r.get("output", {})
    share = f"{100 * out['share']:.2f}%" if "share" in out else out.get("error", "-")
    print(f"ours [{r.get('setting', '')}] {r.get('scheme', '')} {r['precision']}: "
          f"{r['simulated_per_wall_second']:.4g} simulated s per wall s, "
          f"{r['fluid_particle_steps_per_second']:.3g} fluid particle-steps/s "
          f"(total {r['particle_steps_per_second']:.3g})")
    print(f"  {r['fluid']:,} fluid + {r['walls']:,} wall particles, "
          f"h = {r['smoothing_length']:.4g} m, {r['mean_neighbours']:.1f} neighbours "
          f"(target {r['neighbours_target']:g}; skin entries {100 * r['skin_fraction']:.0f}% "
          f"of the fluid rows' list); cfl {r['cfl']:g}, force factor {r['force_factor']:g}")
    print(f"  {r['steps']:,} steps (binding dt limit: "
          + ", ".join(f"{k} {v}" for k, v in r["dt_binding"].items() if v)
          + f"), {r['list_builds']} list builds, t = {r['simulated_seconds']:.4g} s in "
          f"{r['seconds']:.2f} s; set-up {r['setup_seconds']:.1f} s; peak RSS "
          f"{r['peak_rss_mib']:.0f} MiB")
    print(f"  {'sweep':<8} {'entries/eval':>12} {'in support':>11} {'entries/s':>10} "
          f"{'pairs/s':>9} {'of limit':>8}   (rates in the sweep's own stage time)")
    for name, sw in r["sweeps"].items():
        print(f"  {name:<8} {sw['entries_per_evaluation']:>12,.0f} "
              f"{sw['within_per_evaluation']:>11,.0f} {sw['entries_per_second']:>10.3g} "
              f"{sw['within_per_second']:>9.3g} {100 * sw['limit_ratio']:>7.1f}%")
    print(f"  step: {r['sweeps_per_evaluation']} sweeps x {r['evaluations'] / r['steps']:.0f} "
          f"evaluations; {r['pairs_within_per_second']:.3g} pairs in support/s "
          f"({r['pair_visits_per_second']:.3g} list entries/s) over the stepping time = "
          f"{100 * r['limit_ratio']:.1f}% of {r['limit']:.0e}")
    shares = ", ".join(f"{k} {100 * v:.1f}%" for k, v in
                       sorted(r["stage_share"].items(), key=lambda kv: -kv[1]))
    print(f"  stage share: {shares}")
    if "share" in out:
        print(f"  output: a frame {1e3 * out['frame_seconds']:.1f} ms (first "
              f"{1e3 * out['first_frame_seconds']:.1f} ms) against "
              f"{out['stepping_seconds_per_interval']:.2f} s of stepping per "
              f"{out['output_interval']:g} s interval ({out['steps_per_interval']:.0f} steps): "
              f"{share} (target <= 5%)")
    else:
        print(f"  output: {share}")


def print_pysph(p):
    sim = p.get("simulated_per_wall_second")
    print(f"PySPH 1.0b2 dam_break_3d --dx {p['dx']:g} --hdx {p['hdx']:g} "
          f"[{p.get('setting', '')}]: "
          + (f"{sim:.4g} simulated s per wall s, " if sim else "")
          + f"{p['fluid_particle_steps_per_second']:.3g} fluid particle-steps/s (total "
          f"{p['particle_steps_per_second']:.3g}); {p['fluid']:,} fluid of "
          f"{p['particles']:,} particles, ~{p['neighbours_nominal']:.0f} neighbours, "
          f"{p['steps']:,} steps in {p['seconds']:.2f} s")


def _accuracy_cells(acc):
    if not acc:
        return "- | -"
    if "error" in acc:
        return "failed | failed"
    return f"{acc['front_max']:.3f} a | {acc['height_max']:.3f} x 2a"


def _ratio(a, b, key):
    return a[key] / b[key] if a.get(key) and b.get(key) else None


def summary_table(results, pysph, accuracy):
    """One row per run, the headline (simulated s per wall s) first; the ratios to the
    PySPH run of the same setting and repetition. Returns the per-repetition ratios."""
    print("\n| run | setting | rep | sim s / wall s | fluid p-steps/s | fluid | neighbours | "
          "steps | front vs M&M (2D) | height vs M&M (2D) | ratio sim s/wall s | "
          "ratio per step |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios = {}
    for r in results:
        p = next((q for q in pysph if q["setting"] == r["setting"]
                  and q["repeat"] == r["repeat"]), None)
        rs = _ratio(r, p, "simulated_per_wall_second") if p else None
        rp = _ratio(r, p, "fluid_particle_steps_per_second") if p else None
        key = f"{r['setting']} {r['scheme']} {r['precision']}"
        ratios.setdefault(key, []).append({"simulated_per_wall_second": rs, "per_step": rp})
        print(f"| ours {r['scheme']} {r['precision']} | {r['setting']} | {r['repeat']} | "
              f"{r['simulated_per_wall_second']:.4g} | "
              f"{r['fluid_particle_steps_per_second']:.3g} | {r['fluid']:,} | "
              f"{r['mean_neighbours']:.0f} | {r['steps']:,} | "
              f"{_accuracy_cells(accuracy.get(('ours', r['setting'], r['scheme'], r['precision'])))} | "
              f"{f'{rs:.2f}' if rs else '-'} | {f'{rp:.2f}' if rp else '-'} |")
    for p in pysph:
        sim = p.get("simulated_per_wall_second")
        print(f"| PySPH 1.0b2 dx {p['dx']:g} hdx {p['hdx']:g} | {p['setting']} | "
              f"{p['repeat']} | {f'{sim:.4g}' if sim else '-'} | "
              f"{p['fluid_particle_steps_per_second']:.3g} | {p['fluid']:,} | "
              f"~{p['neighbours_nominal']:.0f} | {p['steps']:,} | "
              f"{_accuracy_cells(accuracy.get(('pysph', p['setting'])))} | 1 | 1 |")
    return ratios


SETTINGS = ("defaults", "matched")


def _plan(args, size):
    """The measured runs of one fluid count: (setting, our config or None, PySPH's hdx)."""
    for setting in args.settings:
        neighbours = None if setting == "defaults" else args.neighbours
        hdx = None if setting == "defaults" else pysph_hdx_for(args.neighbours)
        for scheme, precision in itertools.product(args.scheme, args.precision):
            yield setting, {"scheme": scheme, "protocol": args.protocol,
                            "spacing": spacing_for(size), "steps": args.steps,
                            "end_time": args.end_time, "neighbours": neighbours,
                            "threads": args.threads, "precision": precision,
                            "frames": args.frames, "limit": args.limit, "setting": setting,
                            "overrides": dict(parse_override(t) for t in args.overrides),
                            "rebuild_every_step": args.rebuild_every_step}, hdx


def _measure(args, size, rep, results, pysph):
    """One repetition at one fluid count: each setting's runs, ours then PySPH's."""
    dx = args.pysph_dx or pysph_dx_for(size)
    done = set()
    for setting, config, hdx in _plan(args, size):
        r = run_child(config)
        r.update(target_fluid=size, repeat=rep)
        results.append(r)
        print_ours(r)
        if args.pysph and setting not in done:
            done.add(setting)
            p = run_pysph(args.pysph, dx, args.threads, hdx=hdx,
                          steps=args.steps if args.protocol == "rest" else None,
                          end_time=args.end_time if args.protocol == "developing" else None)
            p.update(target_fluid=size, repeat=rep, setting=setting)
            pysph.append(p)
            print_pysph(p)


def _companions(args, results, pysph):
    """Each setting's 2D accuracy, once per setting (the runs are deterministic)."""
    accuracy = {}
    for r in results:
        key = ("ours", r["setting"], r["scheme"], r["precision"])
        if key not in accuracy:
            try:
                accuracy[key] = ours_companion(r, args.threads, args.companion_end)
            except Exception as err:  # noqa: BLE001 (a failed run is a result: say so)
                accuracy[key] = {"error": f"{type(err).__name__}: {err}"}
            print(f"accuracy, ours [{r['setting']}] {r['scheme']}: {accuracy[key]}")
    for p in pysph:
        key = ("pysph", p["setting"])
        if key not in accuracy:
            try:
                accuracy[key] = pysph_companion(args.pysph, p, args.threads,
                                                args.companion_end)
            except Exception as err:  # noqa: BLE001
                accuracy[key] = {"error": f"{type(err).__name__}: {err}"}
            print(f"accuracy, PySPH [{p['setting']}]: {accuracy[key]}")
    return accuracy


def _arguments():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", choices=["developing", "rest"], default="developing")
    parser.add_argument("--fluid", type=float, nargs="+", default=[22_000],
                        help="target fluid particle counts (default 22000)")
    parser.add_argument("--end-time", type=float, default=0.25,
                        help="developing: simulate t = 0 to this (default 0.25 s; the "
                             "longer window: 1)")
    parser.add_argument("--steps", type=int, default=100, help="rest: steps (default 100)")
    parser.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS),
                        help="defaults: each code's own neighbour count (ours the scene's "
                             "55, PySPH's hdx 1.3); matched: --neighbours for both")
    parser.add_argument("--neighbours", type=float, default=80.0,
                        help="the matched setting's neighbour count (default 80)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--scheme", nargs="+", default=[None],
                        choices=["paper", "delta", "corrected"],
                        help="numerics.scheme (default: the scene's own)")
    parser.add_argument("--precision", nargs="+", default=["float64"],
                        choices=["float64", "float32"])
    parser.add_argument("--repeat", type=int, default=1,
                        help="interleaved repetitions (ours, PySPH, ours, PySPH, ...)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="a scene value for our runs, as `solver run "
                        "--set` takes it (numerics.cfl=0.25 for the previous default); "
                        "repeatable")
    parser.add_argument("--no-accuracy", action="store_true",
                        help="skip the 2D companion runs against Martin & Moyce")
    parser.add_argument("--companion-end", type=float, default=COMPANION_END,
                        help="the 2D companions' end time (default 0.77 s: T = 3.4; "
                             "shorter only for a quick check of the script)")
    parser.add_argument("--frames", type=int, default=3,
                        help="history frames timed after the first, for the output cost")
    parser.add_argument("--limit", type=float, default=PAIR_LIMIT,
                        help="pair evaluations/s the cores could do (default 1e9)")
    parser.add_argument("--rebuild-every-step", action="store_true",
                        help="rest: sort and rebuild the neighbour list every step")
    parser.add_argument("--pysph", metavar="PYTHON",
                        help="python of a PySPH 1.0b2 venv, timed side by side")
    parser.add_argument("--pysph-dx", type=float,
                        help="PySPH's --dx (default: for the same fluid count)")
    parser.add_argument("--json", metavar="FILE", help="write every number here")
    parser.add_argument("--child-config", help=argparse.SUPPRESS)
    parser.add_argument("--child", nargs=6, help=argparse.SUPPRESS)  # the previous interface
    return parser.parse_args()


def main():
    args = _arguments()
    if args.child_config:
        one_run(json.loads(args.child_config))
        return
    if args.child:
        sp, st, nb, th, rb, pr = args.child
        one_run({"protocol": "rest", "spacing": float(sp), "steps": int(st),
                 "neighbours": float(nb), "threads": int(th), "rebuild_every_step": rb == "1",
                 "precision": pr, "end_time": 10.0, "frames": 1, "limit": PAIR_LIMIT})
        return

    before = _uptime()
    what = (f"t = 0 to {args.end_time:g} s (developing flow)" if args.protocol == "developing"
            else f"{args.steps} steps from rest"
            + (", list rebuilt every step" if args.rebuild_every_step else ""))
    print(f"# solver throughput, dam_break_3d, {what}, {args.threads} threads, settings "
          f"{' and '.join(args.settings)} (matched: {args.neighbours:g} neighbours), "
          f"{' and '.join(args.precision)}")
    print(f"# before: {before['uptime']}")
    results, pysph, record = [], [], {"arguments": vars(args), "load_before": before}
    for size in args.fluid:
        for rep in range(args.repeat):
            _measure(args, size, rep, results, pysph)
    mid = _uptime()
    print(f"# after the timed runs: {mid['uptime']}")
    accuracy = {} if args.no_accuracy else _companions(args, results, pysph)
    for size in args.fluid:
        ratios = summary_table([r for r in results if r["target_fluid"] == size],
                               [p for p in pysph if p["target_fluid"] == size], accuracy)
        for key, each in ratios.items():
            if any(e["simulated_per_wall_second"] for e in each):
                print(f"ratio ours {key} / PySPH, each repetition: simulated s per wall s "
                      + ", ".join(f"{e['simulated_per_wall_second']:.2f}" for e in each
                                  if e["simulated_per_wall_second"])
                      + "; per step " + ", ".join(f"{e['per_step']:.2f}" for e in each
                                                   if e["per_step"]))
            record.setdefault("ratio_to_pysph", {})[f"{size:g} {key}"] = each
    after = _uptime()
    print(f"# after: {after['uptime']}")
    record.update(ours=results, pysph=pysph, load_after_timed=mid, load_after=after,
                  accuracy=[{"code": k[0], "setting": k[1], **v} for k, v in accuracy.items()])
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
        print(f"# wrote {args.json}")


if __name__ == "__main__":
    main()
