"""The cases of benchmarks/speed_accuracy.py: one function per case, run in a child process.

Each ``run_<case>(settings, workdir)`` takes one run's settings (a dict of knobs) and
returns a dict with ``error`` and ``error_measure`` (the primary error, named), optional
``error2`` / ``error2_measure``, ``wall_seconds`` (what is timed is named in
``timed``), and counts (``particles``, ``steps``). Solver cases time ``solver.run`` (its
set-up and numba cache load included, as a user waits for it); analysis cases time the
analysis call after one warm-up call on a small input (compilation excluded).

Known answers come from the package (:mod:`flowstruct.lagrangian.analytic_flows`) and from the
tests' helpers (``tests/solver_tests/test_validation.py``, ``tests/flowstruct_tests/test_vgt_accuracy.py``, the reference
reader in ``tests/conftest.py``), imported rather than copied.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
G = 9.81


def _tests_module(name):
    """A helper module of tests/ (its analytic fields and readers), imported by name from
    tests/ or the folders mirroring the packages (tests/solver_tests, tests/flowstruct_tests)."""
    for folder in (REPO / "tests", REPO / "tests" / "solver_tests",
                   REPO / "tests" / "flowstruct_tests"):
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    return __import__(name)


# -- solver runs -------------------------------------------------------------------------------


#: Knob name -> dotted scene key (a knob absent from the settings keeps the scene's value).
SCENE_KEYS = {"neighbours": "neighbours", "kernel": "kernel", "precision": "numerics.precision",
              "cfl": "numerics.cfl", "force_factor": "numerics.force_factor",
              "c_s": "fluid.c_s", "scheme": "numerics.scheme"}


def load_case_scene(name, settings, **fixed):
    """The scene with the settings' knobs applied, ``numerics.scheme`` always among them.

    Returns ``(scene, scheme_applied)``, the scheme as the loaded scene reads it back. The
    plan names a scheme for every solver run: a scene's own default is no base setting
    (``taylor_green_2d`` declares "corrected", the others run the model's "paper"), so a run
    without one is refused rather than run with whatever the scene declares today.
    """
    import solver

    if settings.get("scheme") in (None, ""):
        raise ValueError(f"{name}: the plan must name numerics.scheme for every solver run")
    overrides = dict(fixed)
    for knob, key in SCENE_KEYS.items():
        if settings.get(knob) not in (None, ""):
            overrides[key] = settings[knob]
    scene = solver.load_scene(name, **overrides)
    applied = scene.numerics.scheme
    if applied != settings["scheme"]:
        raise ValueError(f"{name}: asked for scheme {settings['scheme']!r}, got {applied!r}")
    return scene, applied


def timed_solver_run(scene, out, settings):
    """``solver.run`` timed, after an untimed 0.01 s run of the same scene in this process
    (numba's code for these settings compiled or loaded from its cache, as PySPH's timed
    command finds its extension built)."""
    import dataclasses

    import solver
    from flowstruct import open_history

    options = {"overwrite": True, "progress": False, "threads": int(settings.get("threads", 2)),
               "backend": settings.get("backend") or "cpu"}
    warm = dataclasses.replace(scene, end_time=0.01, output_interval=0.01)
    solver.run(warm, Path(out).with_suffix(".warm.nc"), **options)
    t0 = time.perf_counter()
    summary = solver.run(scene, out, **options)
    wall = time.perf_counter() - t0
    return open_history(out), {"wall_seconds": wall, "timed": "solver.run",
                               "particles": summary.particles["total"],
                               "steps": summary.steps}


def _exact_taylor_green(x, t, re=100.0):
    k = 2 * math.pi
    decay = math.exp(-8 * math.pi**2 * t / re)
    return decay * np.stack([-np.cos(k * x[..., 0]) * np.sin(k * x[..., 1]),
                             np.sin(k * x[..., 0]) * np.cos(k * x[..., 1])], axis=-1)


def taylor_green_errors(t, x, v):
    """PySPH's two measures (its example's post_process), maximised over the frames.

    ``l1``: mean |(|v| - |v_exact|)| / mean |v_exact| at a frame; ``linf``: the
    max-speed error |max |v| - U e^{-8 pi^2 t/Re}| / U e^{...}.
    """
    l1, linf = [], []
    for k, tk in enumerate(t):
        speed = np.linalg.norm(v[k], axis=-1)
        exact = np.linalg.norm(_exact_taylor_green(x[k], tk), axis=-1)
        l1.append(np.mean(np.abs(speed - exact)) / np.mean(exact))
        peak = math.exp(-8 * math.pi**2 * tk / 100.0)
        linf.append(abs(speed.max() - peak) / peak)
    return float(np.max(l1)), float(np.max(linf))


def run_taylor_green(settings, workdir):
    nx = int(settings["nx"])
    scene, applied = load_case_scene("taylor_green_2d", settings, spacing=1.0 / nx,
                                     end_time=float(settings["end_time"]),
                                     output_interval=0.1)
    ds, facts = timed_solver_run(scene, Path(workdir) / "tg.nc", settings)
    t, x, v = ds.time.values, ds.position.values, ds.velocity.values
    l1, linf = taylor_green_errors(t, x, v)
    amplitude = _tests_module("test_validation")._taylor_green_amplitude(ds)
    mode = np.max(np.abs(amplitude / np.exp(-8 * math.pi**2 * t / 100.0) - 1))
    return {**facts, "error": l1, "error_measure": "l1_speed_max_t (PySPH's l1)",
            "error2": linf, "error2_measure": "linf_max_speed_max_t (PySPH's linf)",
            "error3": float(mode), "error3_measure": "mode_amplitude_max_t",
            "scheme_applied": applied}


def run_dam_break(settings, workdir):
    validation = _tests_module("test_validation")
    reader = _tests_module("conftest").read_reference_csv
    # a / dx particles across the column (a = 1 m); to T = 3.4, past M&M's last point.
    scene, applied = load_case_scene("dam_break_2d", settings,
                                     spacing=1.0 / float(settings["a_over_dx"]),
                                     end_time=0.77, output_interval=0.01)
    ds, facts = timed_solver_run(scene, Path(workdir) / "db.nc", settings)
    T, Z = validation._surge_front(scene, ds)
    ref = reader("martin_moyce_1952_n2_2_front_table2.csv")
    gap = np.interp(ref["T"], T, Z) - ref["Z"]
    tau, H = validation._residual_height(scene, ds)
    heights = reader("martin_moyce_1952_n2_2_residual_height_table6.csv")
    reached = heights["tau"] <= tau[-1]
    height_gap = np.interp(heights["tau"][reached], tau, H) - heights["H"][reached]
    return {**facts, "error": float(np.max(np.abs(gap))),
            "error_measure": "front_max_abs_dZ (Martin & Moyce table 2, units of a)",
            "error2": float(np.sqrt(np.mean(gap**2))), "error2_measure": "front_rms_dZ",
            "error3": float(np.max(np.abs(height_gap))),
            "error3_measure": "residual_height_max_abs_dH (Martin & Moyce table 6, "
                              "units of 2a, tau <= 2.4)",
            "scheme_applied": applied}


def run_still_water(settings, workdir):
    # The scene leaves negative pressures unclamped, which suits the carried-density
    # schemes; summation density (paper) needs the clamp at its free surface (docs/method.md).
    clamp = {"fluid.clamp_negative_pressure": settings["scheme"] == "paper"}
    scene, applied = load_case_scene("still_water_2d", settings,
                                     spacing=0.5 / float(settings["depth_over_dx"]),
                                     end_time=float(settings["end_time"]),
                                     output_interval=0.05, **clamp)
    ds, facts = timed_solver_run(scene, Path(workdir) / "sw.nc", settings)
    fluid = ds.kind.values == 0
    x, p = ds.position.values[-1, fluid], ds.pressure.values[-1, fluid]
    h, depth, rho0 = scene.smoothing_length, 0.5, scene.fluid.rho0
    # Away from the free surface and the walls (kernel truncation), as tests/test_validation.
    interior = (x[:, 1] > 2 * h) & (x[:, 1] < depth - 2 * h)
    interior &= (x[:, 0] > 2 * h) & (x[:, 0] < 1.0 - 2 * h)
    exact = rho0 * G * (depth - x[interior, 1])
    scale = rho0 * G * depth
    residual = p[interior] - exact
    return {**facts, "error": float(np.sqrt(np.mean(residual**2)) / scale),
            "error_measure": "pressure_rms_vs_hydrostatic / (rho0 g H), last frame",
            "error2": float(np.max(np.abs(residual)) / scale),
            "error2_measure": "pressure_max_abs / (rho0 g H)", "scheme_applied": applied}


# -- analysis on analytic flows -----------------------------------------------------------------


def _vgt_frame(dim, ratio, arrangement, neighbours):
    """Particles (tests/test_vgt_accuracy's arrangements), their field and exact VGT."""
    import flowstruct
    from solver.core.kernels import smoothing_length

    acc = _tests_module("test_vgt_accuracy")
    dx = 1.0 / ratio  # r_c = 1
    x = acc.particles(dim, dx, arrangement)
    v, exact = acc.FIELDS[dim](x)
    h = smoothing_length(dx, neighbours, dim)
    ds = flowstruct.from_arrays(x, v, acc.RHO0 * dx**dim, np.full(len(x), acc.RHO0),
                                h).isel(time=0)
    inside = np.all(np.abs(x) < acc.HALF[dim] - 2 * h, axis=1)
    return ds, exact, inside


def _gradient(ds, method, eps_A):
    import warnings

    from flowstruct import smooth_vgt, velocity_gradient

    A = velocity_gradient(ds, method=method)
    if not eps_A:
        return A
    with warnings.catch_warnings():
        # Unchanged volumes dx^d on random positions exceed smooth_vgt's convexity bound
        # in clumps (tests/test_vgt_accuracy): one iteration, as here, is harmless.
        warnings.filterwarnings("ignore", "smooth_vgt: eps_A", UserWarning)
        return smooth_vgt(A, ds, eps_A=eps_A)


def run_vgt(settings, workdir):
    """Lamb-Oseen (2D) or Burgers (3D) VGT on disordered particles, eq. 27 or corrected."""
    import numba

    acc = _tests_module("test_vgt_accuracy")
    numba.set_num_threads(int(settings.get("threads", 2)))
    dim, method = int(settings["dim"]), settings["vgt_method"]
    eps_A, neighbours = float(settings["eps_A"]), float(settings["neighbours"])
    small, _, _ = _vgt_frame(dim, 2, settings["arrangement"], neighbours)
    _gradient(small, method, eps_A)  # compile or load numba's cache, untimed
    ds, exact, inside = _vgt_frame(dim, float(settings["rc_over_dx"]),
                                   settings["arrangement"], neighbours)
    t0 = time.perf_counter()
    A = _gradient(ds, method, eps_A)
    wall = time.perf_counter() - t0
    flow = {2: "Lamb-Oseen", 3: "Burgers"}[dim]
    return {"wall_seconds": wall, "timed": "velocity_gradient (+ smooth_vgt)",
            "particles": int(ds.sizes["particle"]),
            "error": float(acc.rms_error(A.values, exact, inside)),
            "error_measure": f"vgt_rms_frobenius / max|A| ({flow}, > 2h from the faces)"}


def _double_gyre_seeds(nx, arrangement):
    """Seeds on [0, 2] x [0, 1]: the nx x nx/2 grid, or that grid jittered by 0.2 dx."""
    x = np.linspace(0, 2, nx)
    y = np.linspace(0, 1, nx // 2 + 1)
    seeds = np.stack(np.meshgrid(x, y), axis=-1).reshape(-1, 2)
    if arrangement == "jittered":
        dx = x[1] - x[0]
        seeds = seeds + 0.2 * dx * np.random.default_rng(0).uniform(-1, 1, seeds.shape)
    return seeds


_EXACT_FTLE = {}


def exact_double_gyre_ftle(seeds, T, delta=1e-6, dt=0.01):
    """The FTLE at each seed from the flow-map gradient by central differences of +-delta
    (RK4 at dt = 0.01): the infinitesimal FTLE, the known answer (to ~1e-6)."""
    from flowstruct import advect, double_gyre

    flow, n = double_gyre(), len(seeds)
    offsets = np.array([[delta, 0], [-delta, 0], [0, delta], [0, -delta]])
    ends = advect(flow, (seeds[None] + offsets[:, None]).reshape(-1, 2), 0.0, T, dt=dt)
    ends = ends.reshape(4, n, 2)
    F = np.stack([(ends[0] - ends[1]), (ends[2] - ends[3])], axis=-1) / (2 * delta)
    C = np.einsum("nki,nkj->nij", F, F)
    return np.log(np.linalg.eigvalsh(C)[:, -1]) / (2 * abs(T))


def run_ftle(settings, workdir):
    """Double-gyre FTLE (T = 10): RK4 advection at dt, least squares over k neighbours."""
    import numba

    from flowstruct import advect, double_gyre, ftle_from_flow_map

    numba.set_num_threads(int(settings.get("threads", 2)))
    T, dt, k = 10.0, float(settings["ftle_dt"]), int(settings["neighbours"])
    seeds = _double_gyre_seeds(int(settings["nx"]), settings["arrangement"])
    flow = double_gyre()
    ftle_from_flow_map(seeds[:500], advect(flow, seeds[:500], 0.0, T, dt=dt), T,
                       neighbours=k)  # compile or load numba's cache, untimed
    t0 = time.perf_counter()
    ftle, valid, _ = ftle_from_flow_map(seeds, advect(flow, seeds, 0.0, T, dt=dt), T,
                                        neighbours=k)
    wall = time.perf_counter() - t0
    key = (settings["nx"], settings["arrangement"])  # the same seeds for every k and dt
    if key not in _EXACT_FTLE:
        _EXACT_FTLE[key] = exact_double_gyre_ftle(seeds, T)
    exact = _EXACT_FTLE[key]
    gap = np.abs(ftle - exact)[valid]
    return {"wall_seconds": wall, "timed": "advect + ftle_from_flow_map",
            "particles": len(seeds), "steps": math.ceil(T / dt),
            "error": float(np.median(gap) / exact.max()),
            "error_measure": "ftle_median_abs / max FTLE (exact: +-1e-6 differences)",
            "error2": float(np.percentile(gap, 90) / exact.max()),
            "error2_measure": "ftle_p90_abs / max FTLE"}


# -- Test Case I: the Q-R PDF against the finest run's -------------------------------------------


def _test_case_1_end(spacing, after):
    """The inlet's closing time at this spacing, and the end ``after`` seconds later."""
    import solver
    from solver.geometry import build_particles
    from solver.inlet import Inlet

    scene = solver.load_scene("test_case_1", spacing=spacing)
    particles = build_particles(scene)
    inlet = Inlet(scene, first_id=particles.id.size,
                  initial_fluid_mass=float(particles.mass[particles.kind == 0].sum()))
    return inlet.closing_time, round(inlet.closing_time + after, 6)


def run_test_case_1(settings, workdir):
    """Test Case I run, then one Q-R PDF over the frames after the inlet closes.

    The PDF goes to ``workdir/qr_pdf.npy``; the error (its distance from the finest run's
    PDF) is filled in by the parent once every spacing has run.
    """
    from flowstruct import qr_pdf, smooth_vgt, velocity_gradient

    spacing = float(settings["spacing"])
    t_close, t_end = _test_case_1_end(spacing, float(settings["after"]))
    scene, applied = load_case_scene("test_case_1", settings, spacing=spacing,
                                     end_time=t_end, output_interval=0.05)
    ds, facts = timed_solver_run(scene, Path(workdir) / "tc1.nc", settings)
    t0 = time.perf_counter()
    frames = ds.sel(time=slice(t_close - 1e-9, None))
    A = velocity_gradient(frames, method=settings["vgt_method"])
    eps_A = float(settings["eps_A"])
    if eps_A:
        A = smooth_vgt(A, frames, eps_A=eps_A)
    pdf = qr_pdf(A, bins=int(settings["bins"]), dims=("time", "particle"))
    analysis = time.perf_counter() - t0
    path = Path(workdir) / "qr_pdf.npy"
    np.save(path, pdf.values)
    return {**facts, "wall_seconds": facts["wall_seconds"] + analysis,
            "timed": "solver.run + velocity_gradient + qr_pdf",
            "analysis_seconds": analysis, "pdf_path": str(path), "scheme_applied": applied,
            "error_measure": "qr_pdf_total_variation vs the finest spacing's PDF"}


def pdf_distance(pdf, reference):
    """Total variation distance of two PDFs on the same bins (0: equal, 1: disjoint)."""
    p = np.nan_to_num(pdf) / np.nansum(pdf)
    q = np.nan_to_num(reference) / np.nansum(reference)
    return float(0.5 * np.abs(p - q).sum())


# -- PySPH ---------------------------------------------------------------------------------------


#: GNU time prints the command's own peak resident set (kB), where it is installed.
GNU_TIME = ["/usr/bin/time", "-f", "PEAK_KB %M"] if Path("/usr/bin/time").exists() else []


def _command_peak(stderr):
    import re

    found = re.findall(r"^PEAK_KB (\d+)$", stderr, re.MULTILINE)
    return {"peak_mb": round(int(found[-1]) / 1024, 1)} if found else {}


def run_pysph_taylor_green(settings, workdir):
    """PySPH's taylor_green example (``--openmp``), timed as the whole command.

    Its own error measures from its ``results.npz``: ``l1`` (mean speed error over the mean
    exact speed) and ``linf`` (max-speed error), each the maximum over its output frames.
    """
    import os

    out_dir = Path(workdir) / "pysph_tg"
    cmd = [settings["python"], "-m", "pysph.examples.taylor_green", "--openmp",
           "--scheme", settings["scheme"], "--nx", str(int(settings["nx"])),
           "--tf", str(settings["end_time"]), "-d", str(out_dir)]
    env = dict(os.environ, OMP_NUM_THREADS=str(int(settings["threads"])))
    env.pop("PYTHONPATH", None)
    t0 = time.perf_counter()
    done = subprocess.run(GNU_TIME + cmd, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    results = np.load(out_dir / "results.npz")
    return {"wall_seconds": wall, "timed": "whole command (python -m ...)",
            **_command_peak(done.stderr),
            "particles": int(settings["nx"]) ** 2,
            "error": float(np.max(results["l1"])),
            "error_measure": "l1_speed_max_t (PySPH's l1)",
            "error2": float(np.max(results["linf"])),
            "error2_measure": "linf_max_speed_max_t (PySPH's linf)"}


def _pysph_dam_break_3d(python, steps, threads):
    """PySPH's dam_break_3d at solver_throughput's size (dx = 0.03), its steps timed by
    its own 'Run took'; the fluid count from its particle-array summary."""
    import os
    import re

    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    env.pop("PYTHONPATH", None)
    with __import__("tempfile").TemporaryDirectory() as d:
        cmd = [python, "-m", "pysph.examples.dam_break_3d", "--openmp", "--dx", "0.03",
               "--max-steps", str(steps), "--disable-output", "-d", d]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    text = done.stdout + done.stderr
    took = float(re.search(r"Run took:\s*([0-9.]+)\s*secs", text).group(1))
    summary = re.findall(r"^\s*(\w+):\s*(\d+)\s*$", text, re.MULTILINE)
    counts = {name: int(n) for name, n in summary}
    total = sum(counts.values()) or 46656  # the baseline README's total
    return {"wall_seconds": took, "timed": "PySPH's 'Run took' (steps only)",
            "particles": total, "fluid_particles": counts.get("fluid", ""), "steps": steps,
            "particle_steps_per_second": total * steps / took,
            "error_measure": "none (throughput)"}


def run_dam_break_3d_throughput(settings, workdir):
    """Particle-steps per second of the 3D dam break, ours or PySPH's (solver_throughput)."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import solver_throughput as st

    steps, threads = int(settings["steps"]), int(settings["threads"])
    if settings["code"] == "pysph":
        return _pysph_dam_break_3d(settings["python"], steps, threads)
    config = {"scheme": settings["scheme"], "protocol": "rest",
              "spacing": st.spacing_for(float(settings["fluid_particles"])), "steps": steps,
              "end_time": 10.0, "neighbours": float(settings["neighbours"]),
              "threads": threads, "precision": settings["precision"], "frames": 1,
              "limit": st.PAIR_LIMIT, "rebuild_every_step": False}
    cmd = [sys.executable, str(REPO / "benchmarks" / "solver_throughput.py"), "--child-config",
           __import__("json").dumps(config)]
    line = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    r = __import__("json").loads(line.strip().splitlines()[-1])
    return {"wall_seconds": r["seconds"], "timed": "the steps after a warm step",
            "particles": r["particles"], "steps": steps, "fluid_particles": r["fluid"],
            "particle_steps_per_second": r["particle_steps_per_second"],
            "error_measure": "none (throughput)", "scheme_applied": r["scheme"]}


CASES = {"taylor_green": run_taylor_green, "dam_break": run_dam_break,
         "still_water": run_still_water, "vgt": run_vgt, "ftle": run_ftle,
         "test_case_1": run_test_case_1, "pysph_taylor_green": run_pysph_taylor_green,
         "dam_break_3d_throughput": run_dam_break_3d_throughput}
