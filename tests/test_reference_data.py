"""The repository's copy of the published reference data loads and is self-consistent.

A transcription error (a lost row, a shifted column, a wrong sign) shows up here before it
shows up as a mysterious validation failure. ``tests/data/reference/README.md`` gives the
sources.
"""

import numpy as np
import pytest
from conftest import REFERENCE, read_reference_csv


def test_every_reference_file_is_documented_and_cited():
    readme = (REFERENCE / "README.md").read_text()
    for path in sorted(REFERENCE.glob("*.csv")):
        assert path.name in readme, f"{path.name} is not described in the README"
        head = [line for line in path.read_text().splitlines() if line.startswith("#")]
        assert any("doi:" in line or "commit" in line or "CONSTRUCTED" in line
                   for line in head), f"{path.name} carries no citation"


@pytest.mark.parametrize("name,rows", [
    ("martin_moyce_1952_n2_2_front_table2.csv", 15),
    ("martin_moyce_1952_n2_2_fig3_pysph.csv", 25),
])
def test_martin_moyce_fronts_advance(name, rows):
    front = read_reference_csv(name)
    assert len(front) == rows
    for width in np.unique(front["a_inch"]) if "a_inch" in front.dtype.names else [None]:
        run = front if width is None else front[front["a_inch"] == width]
        # The front only advances, from the column's own width (Z = 1) onwards.
        assert np.all(np.diff(run["T"]) > 0) and np.all(np.diff(run["Z"]) > 0)
        assert run["Z"][0] > 1.0 and run["T"][0] > 0.0


def test_martin_moyce_table2_on_gauge_marks():
    # Z was read at gauge marks on a 2.25 in column, a quarter inch apart at first and half an
    # inch later: Z - 1 is a whole number of 0.25 in / 2.25 in = 0.111 (rounded to 0.01).
    Z = read_reference_csv("martin_moyce_1952_n2_2_front_table2.csv")["Z"]
    k = (Z - 1.0) / (0.25 / 2.25)
    np.testing.assert_allclose(k, np.round(k), atol=0.06)


def test_martin_moyce_table6_residual_height_falls_on_marks():
    # The column 2a = 4.5 in high fell past marks a quarter inch apart: 1 - H is a whole
    # number of 0.25 in / 4.5 in = 1/18 (rounded to 0.01), one mark per row, in time order.
    table = read_reference_csv("martin_moyce_1952_n2_2_residual_height_table6.csv")
    assert len(table) == 17
    k = (1.0 - table["H"]) * 18
    np.testing.assert_allclose(k, np.arange(1, 18), atol=0.1)
    assert np.all(np.diff(table["tau"]) > 0) and table["tau"][0] > 0.0


@pytest.mark.parametrize("name,coord", [
    ("ghia_1982_table1_u_vertical_centreline.csv", "y"),
    ("ghia_1982_table2_v_horizontal_centreline.csv", "x"),
])
def test_ghia_tables_span_the_cavity(name, coord):
    table = read_reference_csv(name)
    assert len(table) == 17
    assert table[coord][0] == 1.0 and table[coord][-1] == 0.0
    columns = [c for c in table.dtype.names if c.startswith("Re")]
    assert columns == ["Re100", "Re400", "Re1000", "Re3200", "Re5000", "Re7500", "Re10000"]
    # No-slip walls: the lid row is u = 1 (table I) or v = 0 (table II); the floor is at rest.
    lid = 1.0 if coord == "y" else 0.0
    for c in columns:
        assert table[c][0] == lid and table[c][-1] == 0.0


def test_taylor_green_3d_reference_balances_energy():
    tgv = read_reference_csv("tgv3d_re1600_spectral512_hiocfd.csv")
    assert len(tgv) == 2000
    np.testing.assert_allclose(np.diff(tgv["t"]), 0.01, atol=1e-9)
    assert tgv["E_k"][0] == 0.125 and tgv["enstrophy"][0] == 0.375
    # eps = 2 nu enstrophy with nu = 1/1600 (to the file's 3e-5), and eps = -dE_k/dt
    # (central differences, second order in dt = 0.01).
    np.testing.assert_allclose(tgv["eps"], 2 / 1600 * tgv["enstrophy"], rtol=1e-4)
    dEdt = np.gradient(tgv["E_k"], tgv["t"])
    np.testing.assert_allclose(-dEdt[1:-1], tgv["eps"][1:-1], rtol=1e-3, atol=1e-7)
    peak = np.argmax(tgv["eps"])
    assert tgv["t"][peak] == pytest.approx(8.97)
    assert tgv["eps"][peak] == pytest.approx(0.012858, abs=5e-7)


def test_topology_cases_are_consistent_with_their_tensors():
    cases = read_reference_csv("vgt_topology_cases.csv")
    assert len(cases) == 12
    for row in cases:
        A = np.array([[row[f"A{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
        P = -np.trace(A)
        Q = (P ** 2 - np.trace(A @ A)) / 2
        R = -np.linalg.det(A)
        np.testing.assert_allclose([P, Q, R], [row["P"], row["Q"], row["R"]], atol=1e-9)
        assert row["R_minus_PQ"] == pytest.approx(R - P * Q, abs=1e-9)
