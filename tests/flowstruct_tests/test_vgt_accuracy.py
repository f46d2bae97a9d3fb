"""Accuracy of the VGT estimates (flowstruct.gradients.vgt) on analytic non-linear fields.

Fields (exact ``A = dv/dx`` written out below and checked against central differences):

* 2D Lamb-Oseen vortex, ``v_theta = Gamma/(2 pi r) (1 - exp(-r^2/r_c^2))``, Gamma = r_c = 1;
* 3D Burgers vortex, ``v_r = -a r/2``, ``v_z = a z``,
  ``v_theta = Gamma/(2 pi r) (1 - exp(-a r^2/(4 nu)))``, Gamma = a = 1, nu = 1/4 (r_c = 1).

Particles: a regular lattice, the lattice jittered by up to 0.2 dx along each axis, and a
disordered set (uniform random, the same number density), in a box of half-width 3 r_c
(2D) or 2.5 r_c (3D) centred on the vortex axis; ``m/rho = dx^d``; Wendland C2 with the
default neighbour counts (24 in 2D, 55 in 3D). The error is
``RMS_a |A_a - A_exact(x_a)|_F / max_a |A_exact(x_a)|_F`` over the particles more than
2 h (one support) from the box faces.

Measured (this module, seeds as below; ``eps`` is eq. 28 with one iteration)::

    2D Lamb-Oseen  r_c/dx:    4         8         16     | order 4->8, 8->16
    lattice    sph          2.21e-2   7.33e-3   4.32e-3  | 1.59  0.76
               corrected    1.87e-2   4.05e-3   9.49e-4  | 2.21  2.10
               corr eps=1   3.50e-2   7.86e-3   1.86e-3  | 2.16  2.08
    jittered   sph          3.54e-2   2.70e-2   2.32e-2  | 0.39  0.22
               corrected    1.99e-2   5.00e-3   1.64e-3  | 1.99  1.61
    disordered sph          1.48e-1   1.20e-1   1.22e-1  | 0.30 -0.02
               corrected    3.57e-2   1.55e-2   6.55e-3  | 1.21  1.24

    3D Burgers     r_c/dx:    2         4                | order 2->4
    lattice    sph          1.71e-2   1.17e-2            | 0.54
               corrected    1.21e-2   2.53e-3            | 2.25
    jittered   sph          9.52e-2   9.30e-2            | 0.03
               corrected    1.27e-2   2.91e-3            | 2.13
    disordered sph          3.11e-1   3.44e-1            | -0.15
               corrected    1.73e-2   5.46e-3            | 1.66

Eq. 27 (``"sph"``) does not converge once h/dx is fixed: on the lattice it tends to the
lattice-moment bias (1.2% in 2D), on disordered particles its zeroth-order error (the
missing ``sum_b V_b grad W_ab`` cancellation) stays at 10-30%. The corrected estimate is
second order on the lattice and on the small jitter, first to second order on disordered
particles.

Smoothing (eq. 28, one iteration), error against eps_A = 0, 0.25, 0.5, 1::

    2D r_c/dx = 16   lattice corrected   9.49e-4  1.18e-3  1.40e-3  1.86e-3
                     disordered sph      1.22e-1  1.09e-1  9.82e-2  8.87e-2
                     disordered corr     6.55e-3  6.75e-3  7.18e-3  8.56e-3
    3D r_c/dx = 4    disordered sph      3.44e-1  2.96e-1  2.53e-1  2.04e-1

On an accurate estimate (corrected) eq. 28 only adds its diffusion bias ``~ eps_A h^2
lap A``: the error grows with eps_A everywhere (keeping the order, 2.08 at eps_A = 1 on
the 2D lattice). On the noisy eq. 27 estimate on disordered particles it averages noise
away and the error falls with eps_A, but stays 10-40x the unsmoothed corrected error.
(On the disordered set, with volumes ``dx^d`` regardless of clumping, eps_A = 0.5 and 1
exceed the convexity bound ``1/max_a D_a`` = 0.40-0.51 and smooth_vgt warns; one
iteration is harmless, repeated ones at eps_A = 1 would not be: see smooth_vgt.)
"""

import warnings

import numpy as np
import pytest

import flowstruct
from flowstruct import smooth_vgt, velocity_gradient
from solver.core.kernels import smoothing_length

RHO0 = 1000.0
NEIGHBOURS = {2: 24.0, 3: 55.0}
ARRANGEMENTS = ("lattice", "jittered", "disordered")
METHODS = ("sph", "corrected")
EPS = (0.0, 0.25, 0.5, 1.0)
#: r_c / dx; 3D stops at 4 (8000 particles) to keep the module under ~15 s.
RATIOS = {2: (4, 8, 16), 3: (2, 4)}
HALF = {2: 3.0, 3: 2.5}


# -- the analytic fields ---------------------------------------------------------------------


def _profile(r2, rc2):
    """``g = (1 - exp(-s)) / r^2`` and ``g'(r) / r`` for ``s = r^2 / r_c^2``.

    ``g'(r)/r = (2/r_c^4) (s e^-s - (1 - e^-s)) / s^2``: both cancel catastrophically near
    the axis, where the Taylor series ``g = (1 - s/2 + s^2/6)/r_c^2``,
    ``g'/r = (2/r_c^4)(-1/2 + s/3 - s^2/8)`` are used instead (truncation ~ s^3 < 1e-9).
    """
    s = r2 / rc2
    small = s < 1e-3
    ss = np.where(small, 1.0, s)
    g = np.where(small, (1 - s / 2 + s * s / 6) / rc2, -np.expm1(-ss) / (ss * rc2))
    h = np.where(small, -0.5 + s / 3 - s * s / 8, (ss * np.exp(-ss) + np.expm1(-ss)) / ss**2)
    return g, 2.0 * h / rc2**2


def lamb_oseen(x, gamma=1.0, rc=1.0):
    """Velocity and exact VGT of the Lamb-Oseen vortex at points ``x`` (n, 2).

    ``v = f(r) (-y, x)`` with ``f = v_theta / r = Gamma/(2 pi) g(r)``, so
    ``A = [[-f_r x y / r, -f - f_r y^2 / r], [f + f_r x^2 / r, f_r x y / r]]``.
    """
    X, Y = x[:, 0], x[:, 1]
    g, g_r = _profile(X * X + Y * Y, rc * rc)
    c = gamma / (2 * np.pi)
    f, f_r = c * g, c * g_r  # f and f'(r)/r
    v = np.stack([-f * Y, f * X], axis=1)
    A = np.empty((len(x), 2, 2))
    A[:, 0, 0] = -f_r * X * Y
    A[:, 0, 1] = -f - f_r * Y * Y
    A[:, 1, 0] = f + f_r * X * X
    A[:, 1, 1] = f_r * X * Y
    return v, A


def burgers(x, gamma=1.0, a=1.0, nu=0.25):
    """Burgers vortex at points ``x`` (n, 3): a Lamb-Oseen vortex of core radius
    ``r_c = sqrt(4 nu / a)`` in the x-y plane plus the axisymmetric strain
    ``(-a x/2, -a y/2, a z)``, whose gradient is ``diag(-a/2, -a/2, a)``."""
    v2, A2 = lamb_oseen(x[:, :2], gamma, np.sqrt(4 * nu / a))
    v = np.empty_like(x)
    A = np.zeros((len(x), 3, 3))
    v[:, :2] = v2 - 0.5 * a * x[:, :2]
    v[:, 2] = a * x[:, 2]
    A[:, :2, :2] = A2 - 0.5 * a * np.eye(2)
    A[:, 2, 2] = a
    return v, A


FIELDS = {2: lamb_oseen, 3: burgers}


@pytest.mark.parametrize("dim", [2, 3])
def test_exact_gradients_match_finite_differences(dim):
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.5, 2.5, (400, dim))
    x[:5, :2] *= 1e-3  # a few points next to the axis (the series branch)
    x[5, :2] = 0.0  # and on it
    field = FIELDS[dim]
    _, A = field(x)
    step = 1e-5
    fd = np.empty_like(A)
    for j in range(dim):
        e = np.zeros(dim)
        e[j] = step
        fd[:, :, j] = (field(x + e)[0] - field(x - e)[0]) / (2 * step)
    # Central differences: truncation ~ step^2 |v'''| ~ 1e-10, round-off ~ 1e-16/step.
    np.testing.assert_allclose(A, fd, atol=1e-8)
    # Incompressible, as both vortices are.
    np.testing.assert_allclose(np.trace(A, axis1=1, axis2=2), 0.0, atol=1e-12)


# -- particles and errors ----------------------------------------------------------------------


def particles(dim, dx, arrangement, seed=0):
    half = HALF[dim]
    n = round(2 * half / dx)
    axis = (np.arange(n) + 0.5) * dx - half
    grid = np.meshgrid(*([axis] * dim), indexing="ij")
    x = np.stack([g.ravel() for g in grid], axis=1)
    rng = np.random.default_rng(seed)
    if arrangement == "jittered":
        x = x + 0.2 * dx * rng.uniform(-1.0, 1.0, x.shape)
    elif arrangement == "disordered":
        x = rng.uniform(-half, half, x.shape)
    return x


def rms_error(A, exact, mask):
    err = np.sqrt(((A - exact) ** 2).sum(axis=(1, 2)))[mask]
    return np.sqrt(np.mean(err**2)) / np.sqrt((exact[mask] ** 2).sum(axis=(1, 2))).max()


@pytest.fixture(scope="module")
def errors():
    """``errors[dim, arrangement, method, eps_A]`` = list of errors over ``RATIOS[dim]``."""
    out = {}
    for dim in (2, 3):
        for arrangement in ARRANGEMENTS:
            for ratio in RATIOS[dim]:
                dx = 1.0 / ratio  # r_c = 1
                x = particles(dim, dx, arrangement)
                v, exact = FIELDS[dim](x)
                h = smoothing_length(dx, NEIGHBOURS[dim], dim)
                ds = flowstruct.from_arrays(x, v, RHO0 * dx**dim, np.full(len(x), RHO0),
                                            h).isel(time=0)
                mask = np.all(np.abs(x) < HALF[dim] - 2 * h, axis=1)
                assert mask.sum() >= 50
                for method in METHODS:
                    A = velocity_gradient(ds, method=method)
                    for eps in EPS:
                        with warnings.catch_warnings():
                            # Random positions with unchanged volumes m/rho = dx^d: in
                            # clumps sum_b V_b W_ab reaches ~2.5, so 1/max_a D_a is only
                            # 0.40-0.51 and smooth_vgt warns (rightly: repeated iterations
                            # at eps_A = 1 would blow up there, the limit is ~0.9); one
                            # iteration, as measured here, is harmless.
                            warnings.filterwarnings("ignore", "smooth_vgt: eps_A",
                                                    UserWarning)
                            S = smooth_vgt(A, ds, eps_A=eps) if eps else A
                        out.setdefault((dim, arrangement, method, eps), []).append(
                            rms_error(S.values, exact, mask))
    return out


def orders(dim, errs):
    r = np.asarray(RATIOS[dim], dtype=float)
    return -np.diff(np.log(errs)) / np.diff(np.log(r))


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_is_second_order_on_the_lattice(errors, dim):
    # Measured 2.21, 2.10 (2D) and 2.25 (3D); the issue asks for >= ~1.5, 1.8 keeps margin.
    for eps in EPS:  # smoothing adds an O(h^2) bias: same order (2D eps=1: 2.16, 2.08)
        assert (orders(dim, errors[dim, "lattice", "corrected", eps]) > 1.8).all()
    # Jittered by 0.2 dx: measured 1.99, 1.61 (2D), 2.13 (3D).
    assert (orders(dim, errors[dim, "jittered", "corrected", 0.0]) > 1.4).all()
    # Disordered: measured 1.21, 1.24 (2D), 1.66 (3D): at least first order.
    assert (orders(dim, errors[dim, "disordered", "corrected", 0.0]) > 1.0).all()
    # Finest resolution: within 0.3% (2D) / 0.6% (3D) of the peak gradient on the lattice.
    assert errors[dim, "lattice", "corrected", 0.0][-1] < {2: 1.5e-3, 3: 4e-3}[dim]


@pytest.mark.parametrize("dim", [2, 3])
def test_sph_does_not_converge_off_lattice(errors, dim):
    # Eq. 27 is zeroth-order consistent only: on disordered particles its error stays at
    # 12% (2D) / 34% (3D) of the peak gradient whatever the resolution (orders 0.3, -0.02;
    # -0.15).
    assert (orders(dim, errors[dim, "disordered", "sph", 0.0]) < 0.5).all()
    assert min(errors[dim, "disordered", "sph", 0.0]) > 0.1
    # On the lattice it approaches the lattice-moment bias (1.2% in 2D) from above.
    assert errors[dim, "lattice", "sph", 0.0][-1] > 3e-3


@pytest.mark.parametrize("arrangement", ["jittered", "disordered"])
@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_beats_sph_off_lattice(errors, dim, arrangement):
    sph = np.asarray(errors[dim, arrangement, "sph", 0.0])
    cor = np.asarray(errors[dim, arrangement, "corrected", 0.0])
    # Measured ratio sph/corrected 1.8, 5.4, 14 (2D jittered), 4.1, 7.8, 19 (2D
    # disordered), 7.5, 32 (3D jittered), 18, 63 (3D disordered).
    assert (cor < 0.6 * sph).all()
    assert cor[-1] < 0.15 * sph[-1]


@pytest.mark.parametrize("dim", [2, 3])
def test_effect_of_eps_A(errors, dim):
    steps = lambda key: np.diff(np.asarray([errors[key + (e,)] for e in EPS]), axis=0)
    # On the corrected estimate eq. 28 only adds its diffusion bias: the error grows with
    # eps_A on every arrangement and resolution (2D lattice, r_c/dx = 16: 0.95e-3 at
    # eps_A = 0 to 1.86e-3 at 1).
    for arrangement in ARRANGEMENTS:
        assert (steps((dim, arrangement, "corrected")) > 0).all(), arrangement
    # On the noisy eq. 27 estimate of disordered particles it averages the noise away: the
    # error falls with eps_A (2D, r_c/dx = 16: 0.122 to 0.089; 3D, 4: 0.344 to 0.204) ...
    assert (steps((dim, "disordered", "sph")) < 0).all()
    # ... but no eps_A brings eq. 27 near the unsmoothed corrected estimate.
    best_sph = min(errors[dim, "disordered", "sph", e][-1] for e in EPS)
    assert best_sph > 5 * errors[dim, "disordered", "corrected", 0.0][-1]
