"""solver.core.operators: the corrected gradient and its one validity rule on known answers
(docs/method.md, "SPH operators").

Particles on a lattice jittered by 0.2 dx (Wendland C2, the solvers' default neighbour
counts), in a block whose six (four) faces are free surfaces, so that the interior and the
surface layers are both tested. A linear field ``f = f0 + G x`` (a solid rotation, a pure
strain, a general ``G``) must come out of the corrected gradient to round-off: 1e-10
relative to ``|G|`` (the moment matrices' condition numbers are below 40, so round-off
stays near 1e-13); eq. 27 alone is off by more than 1e-3 there, so the test can fail.
"""

import math

import numba
import numpy as np
import pytest

from solver.core.kernels import (
    DEFAULT_NEIGHBOURS,
    KernelConstants,
    kernel_shape_any,
    kernel_shape_dq_over_q_any,
    pair_kernel,
    smoothing_length,
)
from solver.core.linalg import sym_det, sym_identity
from solver.core.neighbours import make_grid, minimum_image, neighbour_list
from solver.core.operators import (
    MOMENT_SHAPE_MIN,
    corrected_gradient,
    gradient_pair,
    moment_inverse,
    moment_pair,
    moment_valid,
    shepard,
    support_complete,
)

EXACT = 1e-10


@numba.njit
def _particle_gradient(a, position, volume, field, nbr, count, kernel, box):
    """Eq. 27 (``t``), the moment matrix (``m``) and the Shepard sums of particle ``a``."""
    dim = position.shape[1]
    m = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    t = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    fw = 0.0
    wsum = 0.0
    for j in range(count[a]):
        b = nbr[a, j]
        d0 = minimum_image(position[a, 0] - position[b, 0], box[0][0], box[1][0])
        d1 = minimum_image(position[a, 1] - position[b, 1], box[0][1], box[1][1])
        d2 = 0.0
        if dim == 3:
            d2 = minimum_image(position[a, 2] - position[b, 2], box[0][2], box[1][2])
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 >= kernel.support2 or r2 == 0.0:
            continue
        q = math.sqrt(r2) * kernel.inv_h
        w = volume[b] * kernel.dw_over_h * kernel_shape_dq_over_q_any(kernel.kernel_id, q)
        m = moment_pair(m, w, d0, d1, d2)
        f2 = field[b, 2] - field[a, 2] if dim == 3 else 0.0
        t = gradient_pair(t, field[b, 0] - field[a, 0], field[b, 1] - field[a, 1], f2,
                          w * d0, w * d1, w * d2, dim)
        vw = volume[b] * kernel.w_factor * kernel_shape_any(kernel.kernel_id, q)
        fw += vw * field[b, 0]
        wsum += vw
    return m, t, shepard(fw, wsum)


@numba.njit
def gradients(position, volume, field, nbr, count, kernel, box):
    """Per particle: eq. 27, the corrected gradient, validity, completeness, Shepard."""
    n, dim = position.shape
    plain = np.zeros((n, 9))
    corrected = np.zeros((n, 9))
    valid = np.zeros(n, dtype=np.bool_)
    complete = np.zeros(n, dtype=np.bool_)
    interpolated = np.zeros(n)
    for a in range(n):
        m, t, interpolated[a] = _particle_gradient(a, position, volume, field, nbr, count,
                                                   kernel, box)
        valid[a], inverse = moment_inverse(m, dim)
        complete[a] = support_complete(m, dim)
        c = corrected_gradient(t, inverse, dim)
        for e in range(9):
            plain[a, e] = t[e]
            corrected[a, e] = c[e]
    return plain, corrected, valid, complete, interpolated


def block(dim, n, jitter=0.2, seed=0):
    """A jittered lattice of ``n`` particles per axis, spacing 1/n, and its kernel."""
    dx = 1.0 / n
    axis = (np.arange(n) + 0.5) * dx
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    rng = np.random.default_rng(seed)
    position = grid + rng.uniform(-jitter, jitter, grid.shape) * dx
    h = smoothing_length(dx, DEFAULT_NEIGHBOURS[dim], dim)
    return position, np.full(len(position), dx**dim), KernelConstants("wendland_c2", h, dim)


def run(position, volume, k, field, periodic=None, lower=None, upper=None):
    dim = position.shape[1]
    periodic = np.zeros(dim, bool) if periodic is None else np.asarray(periodic)
    lower = position.min(axis=0) - 1e-9 if lower is None else lower
    upper = position.max(axis=0) + 1e-9 if upper is None else upper
    grid = make_grid(lower, upper, periodic, k.support)
    kind = np.zeros(len(position), np.int8)
    _, _, _, nbr, count, _ = neighbour_list(position, kind, grid, k.support)
    out = gradients(position, volume, np.ascontiguousarray(field), nbr, count, pair_kernel(k),
                    (grid.periodic, grid.length))
    return [o.reshape(-1, 3, 3)[:, :dim, :dim] if o.ndim == 2 and o.shape[1] == 9 else o
            for o in out]


def linear_fields(dim):
    rotation = np.zeros((dim, dim))
    rotation[0, 1], rotation[1, 0] = -2.0, 2.0  # solid rotation, omega = 2 about z
    strain = np.diag([1.5, -1.5] if dim == 2 else [1.0, 0.5, -1.5])  # pure, traceless
    general = np.random.default_rng(7).normal(size=(dim, dim))
    return {"solid rotation": rotation, "pure strain": strain, "general": general}


def depth(position, k):
    """Each particle's distance to the nearest face of the block, in units of the support."""
    return np.minimum(position, 1.0 - position).min(axis=1) / k.support


@pytest.mark.parametrize("dim,n", [(2, 24), (3, 12)])
@pytest.mark.parametrize("name", ["solid rotation", "pure strain", "general"])
def test_linear_field_exact_inside_and_at_the_free_surface(dim, n, name):
    position, volume, k = block(dim, n)
    G = linear_fields(dim)[name]
    field = np.zeros((len(position), 3))
    field[:, :dim] = position @ G.T + 0.3
    plain, corrected, valid, complete, _ = run(position, volume, k, field)
    scale = np.abs(G).max()
    assert valid.all(), "every particle of a block, corners included, is corrected"
    error = np.abs(corrected - G).max(axis=(1, 2)) / scale
    assert error.max() < EXACT
    inside, surface = depth(position, k) > 1.0, depth(position, k) < 0.25
    assert inside.sum() > 0 and surface.sum() > 0
    plain_error = np.abs(plain - G).max(axis=(1, 2)) / scale
    assert plain_error[inside].max() > 1e-3  # disorder: eq. 27 is not exact inside
    assert plain_error[surface].min() > 0.1  # truncated support: far off at the surface
    # Marrone's test marks the surface; inside, jitter sends 1 particle in 452 (3D) below it
    assert complete[inside].mean() > 0.99 and not complete[surface].any()


def test_rotation_and_strain_keep_their_parts():
    """The corrected gradient of a solid rotation has no strain part, and that of a pure
    strain no rotation part (to round-off)."""
    position, volume, k = block(2, 24)
    for name, part in (("solid rotation", 1), ("pure strain", -1)):
        G = linear_fields(2)[name]
        field = np.zeros((len(position), 3))
        field[:, :2] = position @ G.T
        _, corrected, _, _, _ = run(position, volume, k, field)
        other = corrected + part * np.swapaxes(corrected, 1, 2)  # S for rotation, W for strain
        assert np.abs(other).max() < EXACT * np.abs(G).max()


def test_periodic_box_interior_everywhere():
    """On a periodic box every particle has a full support: valid and complete."""
    position, volume, k = block(2, 20)
    G = linear_fields(2)["general"]
    field = np.zeros((len(position), 3))
    _, corrected, valid, complete, shepard_ = run(position, volume, k, field + 1.0,
                                                  periodic=[True, True], lower=[0, 0],
                                                  upper=[1, 1])
    assert valid.all() and complete.all()
    assert np.abs(corrected).max() < EXACT  # a constant field has no gradient
    np.testing.assert_allclose(shepard_, 1.0, rtol=1e-13)  # Shepard keeps a constant
    del G


def test_isolated_particle_and_collinear_neighbours_are_not_corrected():
    """M = 0 (no neighbour) and a rank-deficient M (a line of particles) fail the rule:
    L is the identity, the gradient stays finite (eq. 27's, here 0 for the lone one)."""
    k = KernelConstants("wendland_c2", 0.1, 2)
    lone = np.array([[0.5, 0.5], [3.0, 3.0]])
    field = np.zeros((2, 3))
    field[:, 0] = [1.0, 2.0]
    _, corrected, valid, complete, interpolated = run(lone, np.full(2, 0.01), k, field)
    assert not valid.any() and not complete.any()
    assert np.all(corrected == 0.0) and np.all(interpolated == 0.0)
    line = np.stack([np.linspace(0, 1, 21), np.full(21, 0.5)], axis=1)
    field = np.zeros((21, 3))
    field[:, 0] = line[:, 0]
    plain, corrected, valid, _, _ = run(line, np.full(21, 0.0025), k, field)
    assert not valid.any()
    np.testing.assert_array_equal(corrected, plain)
    assert moment_inverse((0.0,) * 6, 3) == (False, sym_identity())


@pytest.mark.parametrize("s", [1e-6, 1e6])
def test_scale_invariant(s):
    """x -> s x (h, volumes and the field with it): the same validity and gradient."""
    position, volume, k = block(2, 16, seed=3)
    G = linear_fields(2)["general"]
    field = np.zeros((len(position), 3))
    field[:, :2] = position @ G.T
    ref = run(position, volume, k, field)
    ks = KernelConstants("wendland_c2", k.h * s, 2)
    scaled = run(position * s, volume * s**2, ks, field * s)
    np.testing.assert_array_equal(scaled[2], ref[2])
    np.testing.assert_allclose(scaled[1], ref[1], rtol=0, atol=1e-11)


def old_solver_inverse(m, dim):
    """The solver's rule and inverse as passes.py wrote them (store_inverse_2d/3d), the
    reference the core must match to the bit."""
    m00, m01, m02, m11, m12, m22 = m
    if dim == 2:
        det = m00 * m11 - m01 * m01
        scale = 0.5 * (m00 + m11)
        if det > 0.1 * scale * scale:
            return True, (m11 / det, -m01 / det, 0.0, m00 / det, 0.0, 1.0)
        return False, (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    scale = (m00 + m11 + m22) / 3.0
    if det > 0.1 * scale * scale * scale:
        return True, (c00 / det, c01 / det, c02 / det, (m00 * m22 - m02 * m02) / det,
                      (m02 * m01 - m00 * m12) / det, (m00 * m11 - m01 * m01) / det)
    return False, (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_rule_is_the_solvers_to_the_bit_and_scale_free(dim):
    """The solver's corrected scheme keeps its results: same validity, same bits; and the
    rule does not change under M -> c M."""
    rng = np.random.default_rng(dim)
    kept = 0
    for _ in range(400):
        a = rng.normal(size=(dim, dim)) * rng.uniform(0.01, 1.0, dim)  # from round to thin
        full = np.eye(3)
        full[:dim, :dim] = a @ a.T
        m = (full[0, 0], full[0, 1], full[0, 2], full[1, 1], full[1, 2], full[2, 2])
        if dim == 2:
            m = (m[0], m[1], 0.0, m[3], 0.0, 0.0)
        ok, inverse = moment_inverse(m, dim)
        assert (ok, inverse) == old_solver_inverse(m, dim)
        kept += ok
        for c in (1e-8, 1e8):
            mc = tuple(c * x for x in m)
            if abs(sym_det(m, dim) / (np.trace(full[:dim, :dim]) / dim) ** dim
                   - MOMENT_SHAPE_MIN) > 1e-9:
                assert moment_valid(mc, sym_det(mc, dim), dim) == ok
    assert 0 < kept < 400  # both branches were taken
