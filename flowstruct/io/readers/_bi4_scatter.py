"""Compiled scatters of one DualSPHysics part into the Dataset's rows (by Idp).

A part's particles come in DualSPHysics' cell order, not by id: every field is written to
random rows. numpy's fancy assignment of (n, 3) rows takes a few times longer than reading
the file; one compiled pass writes each particle's row whole (numba, cached on disk).
"""

from __future__ import annotations

import numba

from solver.core.physics import tait_pressure


@numba.njit(cache=True, nogil=True)
def scatter_rows(out, rows, values, axes):
    """``out[rows[i], c] = values[i, axes[c]]`` (float32 or float64 values)."""
    for i in range(rows.size):
        row = rows[i]
        for c in range(axes.size):
            out[row, c] = values[i, axes[c]]


@numba.njit(cache=True, nogil=True)
def scatter_tait(out, rows, rhop, eos):
    """``out[rows[i]]`` = Tait's pressure (the paper's eq. 25, docs/method.md) of
    ``rhop[i]``, ``eos = (B, gamma, rho0)``: what PartVTK writes as Press."""
    b, gamma, rho0 = eos
    for i in range(rows.size):
        out[rows[i]] = tait_pressure(float(rhop[i]), rho0, b, gamma, 0.0)


@numba.njit(cache=True, nogil=True)
def mark_rows(seen, rows):
    """Mark ``rows`` in ``seen``; return (rows outside 0..len(seen)-1, rows seen before)."""
    outside = 0
    repeated = 0
    for i in range(rows.size):
        row = rows[i]
        if row < 0 or row >= seen.size:
            outside += 1
        elif seen[row]:
            repeated += 1
        else:
            seen[row] = 1
    return outside, repeated
