"""Write DualSPHysics ``Part_XXXX.bi4`` / ``Part_Head.ibi4`` files (JBinaryData) for tests.

A small, independent writer of the format that ``flowstruct.io.readers.bi4`` reads, written
from the DualSPHysics sources (<https://github.com/DualSPHysics/DualSPHysics>, LGPL 2.1; no
code copied): ``src/source/JBinaryData.cpp`` (``MakeFileHead``, ``InItemBase``,
``SaveValues``/``InValue``, ``InArrayBase``, ``InStr``, ``InBool``, ``WriteItem``: an item
is its definition, its values, its arrays, then its child items), ``JPartDataBi4.cpp``
(``ConfigBasic``, ``ConfigParticles``, ``ConfigCtes``, ``AddPartInfo``, ``AddPartData``:
the root item ``JPartDataBi4`` with the case's constants and the child ``PART_%04u`` with
``TimeStep``, ``Npok`` and the arrays ``Idp`` (uint), ``Pos`` (float3) or ``Posd``
(double3), ``Vel`` (float3), ``Rhop`` (float)) and ``JPartDataHead.cpp``
(``JPartDataHead::SaveFile``: ``Part_Head.ibi4``).

The benchmark ``benchmarks/bi4_read.py`` uses it for a 1M-particle frame; the tests use it
for runs with particles that leave the domain, 2D runs, double positions and damaged files.
"""

from __future__ import annotations

import os
import struct

import numpy as np

TEXT, BOOL, INT, UINT, ULLONG, FLOAT, DOUBLE, FLOAT3, DOUBLE3 = 1, 2, 7, 8, 10, 11, 12, 22, 23
_FMT = {BOOL: "i", INT: "i", UINT: "I", ULLONG: "Q", FLOAT: "f", DOUBLE: "d"}
_DTYPE = {UINT: "<u4", ULLONG: "<u8", FLOAT: "<f4", DOUBLE: "<f8", FLOAT3: "<f4",
          DOUBLE3: "<f8", INT: "<i4"}


def _str(text):
    raw = text.encode("latin-1")
    return struct.pack("<I", len(raw)) + raw


def _value(name, code, value):
    out = _str(name) + struct.pack("<i", code)
    if code == TEXT:
        return out + _str(value)
    if code in (FLOAT3, DOUBLE3):
        return out + struct.pack("<3" + ("f" if code == FLOAT3 else "d"), *value)
    return out + struct.pack("<" + _FMT[code], int(value) if code == BOOL else value)


def _item_bytes(item):
    """An item: ``{"name", "values": [(name, code, v)], "arrays": [(name, code, array)],
    "items": [child, ...]}`` as JBinaryData writes it (32-bit sizes)."""
    values = item.get("values", [])
    arrays = item.get("arrays", [])
    children = item.get("items", [])
    block = _str("\nVALUES") + struct.pack("<I", len(values))
    block += b"".join(_value(*v) for v in values)
    definition = (_str("\nITEM\n") + _str(item["name"]) + struct.pack("<ii", 0, 0)
                  + _str("%.7E") + _str("%.15E")
                  + struct.pack("<III", len(arrays), len(children), len(block)))
    out = [struct.pack("<I", len(definition)), definition, block]
    for name, code, data in arrays:
        data = np.ascontiguousarray(data, dtype=_DTYPE[code])
        count = data.shape[0]
        base = (_str("\nARRAY") + _str(name) + struct.pack("<ii", 0, code)
                + struct.pack("<II", count, data.nbytes))
        out += [struct.pack("<I", len(base)), base, data.tobytes()]
    out += [_item_bytes(child) for child in children]
    return b"".join(out)


def write_jbinary(path, item):
    """Write ``item`` (see :func:`_item_bytes`) as a JBinaryData file, code ``item["name"]``."""
    title = ("#FileJBD " + item["name"])[:58].ljust(58).encode("latin-1") + b"\n\0"
    head = title + bytes([0, 0, 0, 0])  # little-endian, 32-bit sizes
    assert len(head) == 64
    with open(path, "wb") as f:
        f.write(head)
        f.write(_item_bytes(item))


def case_values(case, *, head=False):
    """The case's values, as JPartDataBi4 (or, ``head=True``, JPartDataHead) stores them.

    ``case``: dict with dp, h, b, gamma, rho0, mass_bound, mass_fluid, counts (fixed,
    moving, floating, fluid), data2d, and optionally app, casename, runcode.
    """
    fixed, moving, floating, fluid = case["counts"]
    rho0_key = "RhopZero" if head else "Rhop0"
    return [
        ("AppName", TEXT, case.get("app", "DualSPHysics5 (flowstruct test writer)")),
        ("CaseName", TEXT, case.get("casename", "Synthetic")),
        ("RunCode", TEXT, case.get("runcode", "00000000")),
        ("Npiece", UINT, case.get("npiece", 1)),
        ("Data2d", BOOL, case.get("data2d", False)),
        ("Data2dPosY", DOUBLE, 0.0),
        ("CaseNp", ULLONG, fixed + moving + floating + fluid),
        ("CaseNfixed", ULLONG, fixed), ("CaseNmoving", ULLONG, moving),
        ("CaseNfloat", ULLONG, floating), ("CaseNfluid", ULLONG, fluid),
        ("CasePosMin", DOUBLE3, (0.0, 0.0, 0.0)), ("CasePosMax", DOUBLE3, (1.0, 1.0, 1.0)),
        ("NpDynamic", BOOL, False), ("ReuseIds", BOOL, False),
        ("Dp", DOUBLE, case["dp"]), ("H", DOUBLE, case["h"]), ("B", DOUBLE, case["b"]),
        (rho0_key, DOUBLE, case["rho0"]), ("Gamma", DOUBLE, case["gamma"]),
        ("MassBound", DOUBLE, case["mass_bound"]), ("MassFluid", DOUBLE, case["mass_fluid"]),
        ("Splitting", BOOL, False),
    ]


def write_part(directory, cpart, case, *, time, idp, pos, vel, rhop, extra=(), posd=False,
               piece=0):
    """Write ``Part_<cpart>.bi4`` (``Part_p<piece>_<cpart>.bi4`` where ``case["npiece"]``
    is over 1): the particles ``idp`` (those still in the domain, or of this piece)."""
    part = {
        "name": f"PART_{cpart:04d}",
        "values": [("Cpart", UINT, cpart), ("TimeStep", DOUBLE, time),
                   ("Npok", UINT, len(idp)), ("Nout", UINT, sum(case["counts"]) - len(idp)),
                   ("Step", UINT, cpart)],
        "arrays": [("Idp", UINT, idp),
                   ("Posd", DOUBLE3, pos) if posd else ("Pos", FLOAT3, pos),
                   ("Vel", FLOAT3, vel), ("Rhop", FLOAT, rhop), *extra],
    }
    root = {"name": "JPartDataBi4", "values": [("Piece", UINT, piece)] + case_values(case),
            "items": [part]}
    name = f"Part_p{piece:02d}_{cpart:04d}.bi4" if case.get("npiece", 1) > 1 else \
        f"Part_{cpart:04d}.bi4"
    path = os.path.join(directory, name)
    write_jbinary(path, root)
    return path


def write_head(directory, case):
    """Write ``Part_Head.ibi4`` with the case's constants and its Mk blocks."""
    fixed, moving, floating, fluid = case["counts"]
    blocks = [(kind, n) for kind, n in (("Fixed", fixed), ("Moving", moving),
                                        ("Floating", floating), ("Fluid", fluid)) if n]
    mk = {"name": "MkBlocks", "values": [("Count", UINT, len(blocks))],
          "items": [{"name": f"MkBlock_{i:03d}", "values": [("Type", TEXT, kind),
                                                            ("Count", UINT, n)]}
                    for i, (kind, n) in enumerate(blocks)]}
    root = {"name": "JPartDataHead",
            "values": [("FmtVersion", UINT, 180324), ("FirstPart", UINT, 0)]
            + case_values(case, head=True),
            "items": [mk]}
    path = os.path.join(directory, "Part_Head.ibi4")
    write_jbinary(path, root)
    return path
