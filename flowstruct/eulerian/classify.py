"""Classify particles by the local flow topology, from the VGT invariants.

:func:`classify_flow` gives Fig. 9's three classes; :func:`classify_topology` gives the
finer sectors (Table I of the paper for compressible 3D, after Chong, Perry & Cantwell
1990; Fig. 1's five 2D topologies). Both return integer CF flag variables (``flag_values``
and ``flag_meanings`` attributes), with ``-1`` where the invariants are NaN (non-fluid
particles, absent particles, zero tensors after normalisation). Precision: invariants of
normalised (eq. 29) tensors computed in float32 carry ``|Delta|`` errors up to 3.4e-7 (2D)
and 3.6e-9 (3D), so float32 and float64 classes differ only where ``|Delta|`` is below
1e-6 (2D) / 1e-8 (3D): never on 400,000 random normal 3D matrices, for 41 % (2D) / 28 %
(3D) of tensors built near the Delta = 0 surface (measured in tests/flowstruct_tests/test_vgt_extremes.py).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..api import public

UNDEFINED = -1
NEITHER = 0
ROTATION = 1
STRAIN = 2

FLOW_CLASSES = {
    UNDEFINED: "undefined",
    NEITHER: "neither",
    ROTATION: "rotation_dominated",
    STRAIN: "strain_dominated",
}

#: Table I sectors (3D, compressible) by code; a letter pair per eigenvalue group:
#: UF/SF unstable/stable focus, /S stretching, /C compressing; UN, SN, S unstable node,
#: stable node, saddle.
SECTORS_3D = {
    1: "S1_UF/C", 2: "S2_UN/S/S", 3: "S3_SN/S/S", 4: "S4_SF/S",
    5: "S5_SF/C", 6: "S6_SN/SN/SN", 7: "S7_UF/S", 8: "S8_UN/UN/UN",
}
SECTORS_2D = {
    1: "unstable_focus", 2: "stable_focus", 3: "unstable_node", 4: "stable_node",
    5: "saddle",
}


def _flag(codes, defined, meanings, long_name):
    da = xr.where(defined, codes, UNDEFINED).astype(np.int8)
    values = sorted(meanings)
    da.attrs = {
        "long_name": long_name,
        "flag_values": np.array(values, dtype=np.int8),
        # CF: flag_meanings is a blank-separated list of words, no blanks inside one.
        "flag_meanings": " ".join(meanings[v].replace("/", "_") for v in values),
    }
    return da


def _defined(inv):
    ok = inv["P"].notnull() & inv["Q"].notnull() & inv["Delta"].notnull()
    if "R" in inv:
        ok = ok & inv["R"].notnull()
    return ok


@public(accessor="invariants", fields=("class",))
def classify_flow(inv):
    """Fig. 9's classes: rotation dominated, strain dominated, neither.

    3D (eq. 21): rotation dominated where ``Q > P^2 / 3`` (which implies ``Delta > 0``, a
    complex pair; the caption's ``Q > 0`` is the incompressible limit), strain dominated
    (hyperbolic) where ``Delta < 0`` (three real eigenvalues), neither otherwise (a focus
    with ``Q <= P^2/3``, or ``Delta = 0``).

    2D: rotation dominated where the eigenvalues are complex, ``Delta_2D = P^2 - 4 Q < 0``
    (eq. 8; the paper's sentence (9) has the sign reversed, see docs/method.md §3);
    strain dominated where they are real and distinct (``Delta_2D > 0``); neither only on
    the degenerate boundary ``Delta_2D = 0``. (In 2D ``Q > P^2/4`` is the same as
    ``Delta_2D < 0``: there is no gap between the two criteria as in 3D.)

    Parameters
    ----------
    inv : xarray.Dataset
        From :func:`flowstruct.invariants` (``dimension`` attribute, or ``R`` present for 3D).

    Returns
    -------
    xarray.DataArray
        ``flow_class`` (int8): 0 neither, 1 rotation dominated, 2 strain dominated, -1
        undefined (NaN invariants); CF ``flag_values``/``flag_meanings`` attributes.
    """
    P, Q, delta = inv["P"], inv["Q"], inv["Delta"]
    three_d = "R" in inv
    if three_d:
        rotation = Q > P * P / 3.0
    else:
        rotation = delta < 0.0
    strain = (delta < 0.0) if three_d else (delta > 0.0)
    codes = xr.where(rotation, ROTATION, xr.where(strain, STRAIN, NEITHER))
    out = _flag(codes, _defined(inv), FLOW_CLASSES,
                "flow class (Fig. 9): rotation or strain dominated")
    return out.rename("flow_class")


@public(accessor="invariants")
def classify_topology(inv):
    """Topology sectors from the invariants: Table I (3D) or Fig. 1 (2D).

    3D, compressible (Chong, Perry & Cantwell 1990), with ``P = -tr A``:

    * ``Delta > 0`` (focus): unstable (complex pair with positive real part) where
      ``R > P Q``, stable where ``R < P Q``; stretching (real eigenvalue > 0) where
      ``R < 0``, compressing where ``R > 0``: S1 UF/C, S4 SF/S, S5 SF/C, S7 UF/S.
    * ``Delta < 0`` (three real eigenvalues): S8 UN/UN/UN (all positive: ``P < 0``,
      ``Q > 0``, ``R < 0``), S6 SN/SN/SN (all negative: ``P > 0``, ``Q > 0``, ``R > 0``),
      otherwise S2 UN/S/S (two positive, ``R > 0``) or S3 SN/S/S (two negative, ``R < 0``).

    2D (Fig. 1), with ``P = -tr A``, ``Q = det A``: saddle where ``Q < 0``; otherwise node
    (``Delta_2D >= 0``) or focus (``Delta_2D < 0``), unstable where ``tr A > 0`` (``P < 0``)
    and stable where ``tr A < 0`` (``P > 0``). Note the paper's wording "stable (P < 0)"
    is reversed for its own ``P = -tr A`` (docs/method.md §3).

    Points on a boundary between sectors (a zero in the tests above) get code 0.

    Returns
    -------
    xarray.DataArray
        ``topology`` (int8), codes 1-8 (3D) or 1-5 (2D), 0 on a sector boundary, -1
        undefined; CF ``flag_values``/``flag_meanings``.
    """
    P, Q, delta = inv["P"], inv["Q"], inv["Delta"]
    if "R" in inv:
        R = inv["R"]
        rpq = R - P * Q
        focus = xr.where(
            rpq > 0,
            xr.where(R > 0, 1, xr.where(R < 0, 7, 0)),   # unstable focus: /C, /S
            xr.where(rpq < 0, xr.where(R < 0, 4, xr.where(R > 0, 5, 0)), 0),
        )
        all_positive = (P < 0) & (Q > 0) & (R < 0)
        all_negative = (P > 0) & (Q > 0) & (R > 0)
        real = xr.where(all_positive, 8, xr.where(all_negative, 6,
                        xr.where(R > 0, 2, xr.where(R < 0, 3, 0))))
        codes = xr.where(delta > 0, focus, xr.where(delta < 0, real, 0))
        meanings, name = SECTORS_3D, "flow topology sector (Table I, 3D compressible)"
    else:
        stable = P > 0
        unstable = P < 0
        focus = xr.where(unstable, 1, xr.where(stable, 2, 0))
        node = xr.where(unstable, 3, xr.where(stable, 4, 0))
        codes = xr.where(Q < 0, 5, xr.where(delta < 0, focus, xr.where(Q > 0, node, 0)))
        meanings, name = SECTORS_2D, "flow topology (Fig. 1, 2D)"
    meanings = {UNDEFINED: "undefined", NEITHER: "sector_boundary", **meanings}
    return _flag(codes, _defined(inv), meanings, name).rename("topology")


@public(accessor="invariants")
def trapping_region(inv):
    """Okubo's trapping region (eq. 10): where every eigenvalue of A has a negative real part.

    There nearby floaters converge (Okubo 1970). With this package's sign convention
    ``P = -tr A`` (see :func:`flowstruct.invariants`):

    - 2D, ``l^2 + P l + Q = 0``: both roots have negative real parts exactly when
      ``P > 0`` and ``Q > 0`` (``tr A < 0``, ``det A > 0``). The paper's words "stable
      (P < 0)" are reversed for its own P (docs/method.md §3).
    - 3D, ``l^3 + P l^2 + Q l + R = 0``: by the Routh-Hurwitz criterion, exactly when
      ``P > 0``, ``R > 0`` and ``P Q - R > 0`` (the 3D generalisation; Okubo's region is
      defined in 2D).

    Returns a boolean DataArray ``trapping_region``, False where the invariants are
    undefined (NaN), with a ``long_name`` and the convention in its attributes.
    """
    P, Q = inv["P"], inv["Q"]
    if "R" in inv:
        R = inv["R"]
        region = (P > 0) & (R > 0) & (P * Q - R > 0)
        rule = "P > 0, R > 0, PQ - R > 0 (Routh-Hurwitz), P = -tr A"
    else:
        region = (P > 0) & (Q > 0)
        rule = "P > 0 and Q = det A > 0, P = -tr A"
    region = region & _defined(inv)
    region.name = "trapping_region"
    region.attrs = {"long_name": "Okubo trapping region (all eigenvalues of A with negative "
                                 "real part)", "rule": rule}
    return region
