"""Synthetic particle histories with known structures, for the tests of flowstruct's
structure labelling, properties, tracking and LAVD (tests/test_structure_*.py)."""

from __future__ import annotations

import numpy as np

import flowstruct

RHO = 1000.0


def jittered_lattice(n, lower, upper, jitter, seed):
    """``n x n`` cell-centred lattice on the box, each point moved by up to ``jitter``
    spacings (uniform) along each axis; returns (points, spacing)."""
    rng = np.random.default_rng(seed)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    dx = (upper - lower) / n
    gx = lower[0] + (np.arange(n) + 0.5) * dx[0]
    gy = lower[1] + (np.arange(n) + 0.5) * dx[1]
    x, y = np.meshgrid(gx, gy, indexing="ij")
    points = np.stack([x.ravel(), y.ravel()], axis=1)
    points += rng.uniform(-jitter, jitter, points.shape) * dx
    return points, dx


def taylor_green_velocity(x):
    """``u = -cos(2 pi x) sin(2 pi y)``, ``v = sin(2 pi x) cos(2 pi y)``: vortices centred
    at (0, 0), (0.5, 0), (0, 0.5), (0.5, 0.5) with vorticity ``4 pi cos cos``, signs
    + - - +; the rotation dominated cells are the squares |x - xc| + |y - yc| < 1/4, each of
    circulation exactly +-1 (substitute u = x + y, v = x - y)."""
    c = 2.0 * np.pi
    return np.stack([-np.cos(c * x[:, 0]) * np.sin(c * x[:, 1]),
                     np.sin(c * x[:, 0]) * np.cos(c * x[:, 1])], axis=1)


def taylor_green(n=40, frames=4, dt=0.02, seed=0):
    """Jittered particles in the periodic unit box, moved by the exact (steady) field."""
    x, dx = jittered_lattice(n, (0, 0), (1, 1), 0.2, seed)
    positions = [x % 1.0]
    for _ in range(frames - 1):
        x = flowstruct.advect(lambda p, t: taylor_green_velocity(p), x, 0.0, dt, steps=4)
        positions.append(x % 1.0)
    positions = np.array(positions)
    velocity = np.array([taylor_green_velocity(p) for p in positions])
    return flowstruct.from_arrays(
        positions, velocity, RHO * dx[0] * dx[1], np.full(positions.shape[:2], RHO),
        1.3 * dx[0], time=dt * np.arange(frames), periodic=np.array([1, 1]),
        domain_lower=np.array([0.0, 0.0]), domain_upper=np.array([1.0, 1.0]))


def lamb_oseen_velocity(x, centre, circulation, core):
    """Lamb-Oseen vortex: ``v_theta = G / (2 pi r) (1 - exp(-r^2 / rc^2))``."""
    d = x - np.asarray(centre)
    r2 = np.maximum((d ** 2).sum(axis=1), 1e-300)
    factor = circulation / (2.0 * np.pi * r2) * (1.0 - np.exp(-r2 / core ** 2))
    return np.stack([-d[:, 1] * factor, d[:, 0] * factor], axis=1)


def lamb_oseen_circulation(radius, circulation, core):
    """Circulation inside the circle of ``radius`` round the centre."""
    return circulation * (1.0 - np.exp(-radius ** 2 / core ** 2))


def vortex_frames(centres_per_frame, *, n=60, half_width=1.0, core=0.2, circulation=1.0,
                  jitter=0.4, seed=1):
    """Frames of Lamb-Oseen vortices at the given centres on the same (fixed) disordered
    particles in [-w, w]^2: a history whose structures appear, move and merge."""
    x, dx = jittered_lattice(n, (-half_width,) * 2, (half_width,) * 2, jitter, seed)
    velocity = []
    for centres in centres_per_frame:
        v = np.zeros_like(x)
        for c in centres:
            v += lamb_oseen_velocity(x, c, circulation, core)
        velocity.append(v)
    frames = len(centres_per_frame)
    return flowstruct.from_arrays(
        np.repeat(x[None], frames, axis=0), np.array(velocity), RHO * dx[0] * dx[1],
        np.full((frames, x.shape[0]), RHO), 1.3 * dx[0], time=np.arange(frames, dtype=float),
        spacing=float(dx[0]))


def double_gyre_history(n=(81, 41), t0=0.0, T=10.0, frames=21, flow=None):
    """Seeds on a grid of [0, 2] x [0, 1] advected through the double gyre, one frame every
    T / (frames - 1): the analytic flow's trajectories as an SPH history."""
    flow = flowstruct.double_gyre() if flow is None else flow
    dx = 2.0 / n[0]
    gx = (np.arange(n[0]) + 0.5) * dx
    gy = (np.arange(n[1]) + 0.5) * (1.0 / n[1])
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1)
    times = t0 + np.linspace(0.0, T, frames)
    positions = [x]
    for k in range(frames - 1):
        x = flowstruct.advect(flow, x, times[k], times[k + 1] - times[k], dt=0.05)
        positions.append(x)
    positions = np.array(positions)
    velocity = np.array([flow(p, t) for p, t in zip(positions, times)])
    return flowstruct.from_arrays(
        positions, velocity, RHO * dx * (1.0 / n[1]), np.full(positions.shape[:2], RHO),
        1.3 * dx, time=times, spacing=dx)


def abc_history(path, frames=3, m=12):
    """A 3D ABC flow on a periodic m^3 lattice whose phase moves by 0.1 per frame
    (rotation-dominated tubes), written by the solver's own HistoryWriter to ``path``."""
    from solver.core.history import HistoryWriter

    dx = 1.0 / m
    g = (np.arange(m) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n, k = len(x), 2 * np.pi
    attrs = {"scene": "synthetic", "kernel": "wendland_c2", "dimension": 3, "spacing": dx,
             "smoothing_length": 1.3 * dx, "neighbours": 70.0, "rho0": RHO, "c_s": 20.0,
             "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0,
             "background_pressure": 0.0, "clamp_negative_pressure": False,
             "periodic": (True, True, True), "domain_lower": (0.0, 0.0, 0.0),
             "domain_upper": (1.0, 1.0, 1.0), "precision": "float64",
             "code_version": "test", "scene_toml": ""}
    with HistoryWriter(path, particle_id=np.arange(n), mass=np.full(n, RHO * dx ** 3),
                       kind=np.zeros(n, np.int8), dimension=3, attrs=attrs) as writer:
        for f in range(frames):
            v = np.stack([np.sin(k * x[:, 2] + 0.1 * f) + np.cos(k * x[:, 1]),
                          np.sin(k * x[:, 0]) + np.cos(k * x[:, 2] + 0.1 * f),
                          np.sin(k * x[:, 1]) + np.cos(k * x[:, 0])], -1)
            writer.write_frame(0.1 * f, x, v, np.full(n, RHO), np.zeros(n))
    return path
