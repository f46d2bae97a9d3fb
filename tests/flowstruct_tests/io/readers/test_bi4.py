"""DualSPHysics' .bi4 output: the JBinaryData parser (flowstruct.io.readers.bi4).

tests/data/dualsphysics_bi4/data/: two parts of a real DualSPHysics 5.2 run (a 3D
hydrostatic tank; provenance in its README), checked against bytes decoded here by hand
with struct. Opening whole runs (flowstruct.io.readers.dualsphysics_bi4) is tested in
test_dualsphysics_bi4.py.
"""

import struct
from pathlib import Path

import numpy as np
import pytest

from flowstruct.io.readers import is_bi4
from flowstruct.io.readers.bi4 import read_bi4_array, read_bi4_structure

DATA = Path(__file__).resolve().parents[3] / "data"
RUN = DATA / "dualsphysics_bi4"
PART0 = RUN / "data" / "Part_0000.bi4"


def _hand_value(raw, name, fmt):
    """A value of the root item found by its bytes: uint32 len, name, int32 type, value."""
    key = struct.pack("<I", len(name)) + name.encode()
    at = raw.index(key) + len(key)
    (code,) = struct.unpack_from("<i", raw, at)
    return code, struct.unpack_from("<" + fmt, raw, at + 4)[0]


def _hand_array(raw, name, dtype, width):
    """An array found by its bytes: "\\nARRAY", name, hide, type, count, size, data."""
    key = struct.pack("<I", 6) + b"\nARRAY" + struct.pack("<I", len(name)) + name.encode()
    at = raw.index(key) + len(key)
    _, code, count, size = struct.unpack_from("<iiII", raw, at)
    data = np.frombuffer(raw, dtype=dtype, count=count * width, offset=at + 16)
    return code, count, size, data.reshape(count, width) if width > 1 else data


def test_parser_agrees_with_bytes_decoded_by_hand():
    raw = PART0.read_bytes()
    assert raw.startswith(b"#FileJBD JPartDataBi4") and is_bi4(PART0)
    root = read_bi4_structure(PART0)
    for name in ("Dp", "H", "B", "Gamma", "Rhop0", "MassFluid"):
        code, value = _hand_value(raw, name, "d")
        assert code == 12 and root.values[name] == value  # 12: double
    code, np_case = _hand_value(raw, "CaseNp", "Q")
    assert code == 10 and root.values["CaseNp"] == np_case == 15844
    part = root.items["PART_0000"]
    code, count, size, idp = _hand_array(raw, "Idp", "<u4", 1)
    assert (code, count, size) == (8, 15844, 4 * 15844) and part.values["Npok"] == count
    np.testing.assert_array_equal(read_bi4_array(part, "Idp"), idp)
    code, _, _, pos = _hand_array(raw, "Pos", "<f4", 3)
    assert code == 22
    np.testing.assert_array_equal(read_bi4_array(part, "Pos"), pos)
    assert set(part.arrays) == {"Idp", "Pos", "Vel", "Rhop", "GradPres"}
    # GenCase's rules: the counts add up, and a particle's mass is RhopZero Dp^3.
    v = root.values
    assert v["CaseNfixed"] + v["CaseNmoving"] + v["CaseNfloat"] + v["CaseNfluid"] == np_case
    assert v["MassFluid"] == pytest.approx(v["Rhop0"] * v["Dp"] ** 3, rel=1e-12)
