"""The small linear algebra of the SPH operators: 2x2 and 3x3 matrices held in registers.

Every function takes and returns scalars and tuples (never arrays), so that the same source
compiles with ``numba.njit`` for the CPU pair loops and with ``numba.cuda.jit(device=True)``
for the GPU's (:func:`solver.core.jit.sph_function`), and a loop keeps its sums in registers.

Two layouts, both padded to 3x3 so that one source serves 2D and 3D (``dim`` says which
part is used):

* a symmetric matrix (the moment matrix ``M_a`` and its inverse ``L_a``, docs/method.md,
  "SPH operators") is the 6-tuple ``(s00, s01, s02, s11, s12, s22)`` of its upper
  triangle; in 2D the entries of z are those of the identity (``s02 = s12 = 0``,
  ``s22 = 1``), the solver's layout of ``L_a``;
* a general matrix (the velocity gradient ``A_a``) is the row-major 9-tuple
  ``(t00, t01, t02, t10, ..., t22)``; in 2D its upper-left 2x2, zeros elsewhere.

The expressions are the solver's (``det``, the cofactors and the inverse, in its order of
operations), so the solver's correction is unchanged to the bit when it calls these.
"""

from __future__ import annotations

import math

from .jit import sph_function


@sph_function(inline=True)
def sym_identity():
    """The 3x3 identity as a symmetric 6-tuple."""
    return (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)


@sph_function(inline=True)
def sym_trace(s, dim):
    """``tr S`` over the first ``dim`` axes of the symmetric 6-tuple ``s``."""
    if dim == 3:
        return s[0] + s[3] + s[5]
    return s[0] + s[3]


@sph_function(inline=True)
def sym_det(s, dim):
    """``det S`` of the symmetric 6-tuple ``s`` (its upper-left 2x2 when ``dim == 2``),
    by cofactors of the first row."""
    s00, s01, s02, s11, s12, s22 = s
    if dim == 3:
        c00 = s11 * s22 - s12 * s12
        c01 = s02 * s12 - s01 * s22
        c02 = s01 * s12 - s02 * s11
        return s00 * c00 + s01 * c01 + s02 * c02
    return s00 * s11 - s01 * s01


@sph_function(inline=True)
def sym_inverse(s, det, dim):
    """``S^-1`` of the symmetric 6-tuple ``s`` with determinant ``det`` (nonzero: the caller
    has tested it, :func:`solver.core.operators.moment_valid`), as a symmetric 6-tuple: the
    adjugate over ``det``. In 2D the z entries are the identity's."""
    s00, s01, s02, s11, s12, s22 = s
    if dim == 3:
        c00 = s11 * s22 - s12 * s12
        c01 = s02 * s12 - s01 * s22
        c02 = s01 * s12 - s02 * s11
        return (c00 / det, c01 / det, c02 / det, (s00 * s22 - s02 * s02) / det,
                (s02 * s01 - s00 * s12) / det, (s00 * s11 - s01 * s01) / det)
    return (s11 / det, -s01 / det, 0.0, s00 / det, 0.0, 1.0)


@sph_function(inline=True)
def sym_times_vector(s, w0, w1, w2):
    """``S w`` for the symmetric 6-tuple ``s`` and the vector ``(w0, w1, w2)``."""
    return (s[0] * w0 + s[1] * w1 + s[2] * w2,
            s[1] * w0 + s[3] * w1 + s[4] * w2,
            s[2] * w0 + s[4] * w1 + s[5] * w2)


@sph_function(inline=True)
def sym_add_outer(s, g, d0, d1, d2):
    """``S + g d (x) d``: the symmetric 6-tuple ``s`` plus ``g`` times the outer product of
    ``d = (d0, d1, d2)`` with itself (``d2 = 0`` in 2D)."""
    gd0 = g * d0
    gd1 = g * d1
    gd2 = g * d2
    return (s[0] + gd0 * d0, s[1] + gd0 * d1, s[2] + gd0 * d2,
            s[3] + gd1 * d1, s[4] + gd1 * d2, s[5] + gd2 * d2)


@sph_function(inline=True)
def sym_smallest_eigenvalue(s, dim):
    """The smallest eigenvalue of the symmetric 6-tuple ``s`` (upper-left 2x2 in 2D), in
    closed form: ``tr/2 - sqrt((s00 - s11)^2/4 + s01^2)`` in 2D; in 3D Smith's (1961)
    ``q + 2 p cos(phi + 2 pi / 3)`` with ``q = tr / 3`` and ``p``, ``phi`` from the
    deviator."""
    m00, m01, m02, m11, m12, m22 = s
    if dim == 2:
        return 0.5 * (m00 + m11) - math.sqrt(0.25 * (m00 - m11) * (m00 - m11) + m01 * m01)
    off = m01 * m01 + m02 * m02 + m12 * m12
    q = (m00 + m11 + m22) / 3.0
    if off == 0.0:
        return min(m00, min(m11, m22))
    b00, b11, b22 = m00 - q, m11 - q, m22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0)
    det = (b00 * (b11 * b22 - m12 * m12) - m01 * (m01 * b22 - m12 * m02)
           + m02 * (m01 * m12 - b11 * m02))
    r = min(1.0, max(-1.0, 0.5 * det / (p * p * p)))
    return q + 2.0 * p * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)


@sph_function(inline=True)
def mat_times_sym(t, s, dim):
    """``T S`` for the row-major 9-tuple ``t`` and the symmetric 6-tuple ``s`` (2D: the
    upper-left 2x2 product, zeros elsewhere)."""
    s00, s01, s02, s11, s12, s22 = s
    if dim == 2:
        return (t[0] * s00 + t[1] * s01, t[0] * s01 + t[1] * s11, 0.0,
                t[3] * s00 + t[4] * s01, t[3] * s01 + t[4] * s11, 0.0, 0.0, 0.0, 0.0)
    return (t[0] * s00 + t[1] * s01 + t[2] * s02, t[0] * s01 + t[1] * s11 + t[2] * s12,
            t[0] * s02 + t[1] * s12 + t[2] * s22,
            t[3] * s00 + t[4] * s01 + t[5] * s02, t[3] * s01 + t[4] * s11 + t[5] * s12,
            t[3] * s02 + t[4] * s12 + t[5] * s22,
            t[6] * s00 + t[7] * s01 + t[8] * s02, t[6] * s01 + t[7] * s11 + t[8] * s12,
            t[6] * s02 + t[7] * s12 + t[8] * s22)


@sph_function(inline=True)
def mat_det(t, dim):
    """``det T`` of the row-major 9-tuple ``t`` (its upper-left 2x2 when ``dim == 2``)."""
    if dim == 2:
        return t[0] * t[4] - t[1] * t[3]
    return (t[0] * (t[4] * t[8] - t[5] * t[7]) - t[1] * (t[3] * t[8] - t[5] * t[6])
            + t[2] * (t[3] * t[7] - t[4] * t[6]))


@sph_function(inline=True)
def mat_trace(t, dim):
    """``tr T`` of the row-major 9-tuple ``t`` over its first ``dim`` axes."""
    if dim == 3:
        return t[0] + t[4] + t[8]
    return t[0] + t[4]


@sph_function(inline=True)
def mat_trace_of_square(t, dim):
    """``tr(T T) = T_ij T_ji`` of the row-major 9-tuple ``t`` over its first ``dim`` axes
    (no float literal: float32 entries stay float32)."""
    if dim == 2:
        return t[0] * t[0] + t[1] * t[3] + t[3] * t[1] + t[4] * t[4]
    # row by row, i.e. the sum over i of the sum over j, as a loop would form it
    return (t[0] * t[0] + t[1] * t[3] + t[2] * t[6] + t[3] * t[1] + t[4] * t[4]
            + t[5] * t[7] + t[6] * t[2] + t[7] * t[5] + t[8] * t[8])


@sph_function(inline=True)
def sym_load(c, a):
    """The symmetric 6-tuple of the 3x3 block ``c[a]`` (its upper triangle)."""
    return (c[a, 0, 0], c[a, 0, 1], c[a, 0, 2], c[a, 1, 1], c[a, 1, 2], c[a, 2, 2])


@sph_function(inline=True)
def sym_store(c, a, s):
    """Write the symmetric 6-tuple ``s`` into the 3x3 block ``c[a]`` (both triangles)."""
    c[a, 0, 0] = s[0]
    c[a, 0, 1] = c[a, 1, 0] = s[1]
    c[a, 0, 2] = c[a, 2, 0] = s[2]
    c[a, 1, 1] = s[3]
    c[a, 1, 2] = c[a, 2, 1] = s[4]
    c[a, 2, 2] = s[5]
