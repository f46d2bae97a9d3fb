"""docs/make_figures.py regenerates the committed figures from the CSVs in docs/ (issue 26):
every case is named in words (no code identifiers on an axis or in a legend), and the
figures are redrawn the same, byte for byte, on the same matplotlib."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import speed_accuracy_plot as plot  # noqa: E402


def _make_figures():
    spec = importlib.util.spec_from_file_location("make_figures", ROOT / "docs" / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _words(text):
    """``text`` without its mathtext ($...$), where '_' is a subscript, not an identifier."""
    return re.sub(r"\$[^$]*\$", "", text)


@pytest.mark.parametrize("name", [n for n, _ in _make_figures().SPEED_ACCURACY])
def test_every_case_and_group_has_readable_names(name):
    rows = plot.read_rows(ROOT / "docs" / name)
    cases = {r["case"] for r in rows} - {"dam_break_3d_throughput"}
    assert cases <= set(plot.MEASURES) and cases <= set(plot.TITLES), cases
    for r in rows:
        if r["timed"]:
            assert r["timed"] in plot.TIMED, r["timed"]
        if r["case"] in cases and r["status"].startswith("ok"):
            label = _words(plot.readable(plot.group_of(r)))
            assert "_" not in label and not re.search(r"\bnb\b", label), label


def test_readable_group_names():
    assert plot.readable("c_s 15.0, threads 1") == "$c_s$ = 15 m/s, 1 thread"
    assert plot.readable("corrected, eps_A 0.5, 24 nb") == (
        "corrected VGT, $\\varepsilon_A$ = 0.5, 24 neighbours")
    assert plot.readable("PySPH edac") == "PySPH EDAC"


def test_the_taylor_green_figures_are_redrawn_identically(tmp_path):
    """The committed Taylor-Green full figures are what the script draws from their CSV
    (the same bytes: matplotlib writes no date into a PNG). Skipped where matplotlib is
    not the version that drew them: its fonts and antialiasing differ between versions."""
    import matplotlib
    from PIL import Image

    committed = ROOT / "docs" / "figures" / "speed_accuracy_taylor_green_full.png"
    with Image.open(committed) as image:
        software = image.info.get("Software", "")
    if f"version{matplotlib.__version__}," not in software:
        pytest.skip(f"drawn by {software!r}, not matplotlib {matplotlib.__version__}")
    rows = plot.read_rows(ROOT / "docs" / "speed_accuracy_taylor_green_full.csv")
    paths = plot.figures(rows, tmp_path, "_full")
    assert set(paths) == {"taylor_green"}
    for name in ("speed_accuracy_taylor_green_full.png",
                 "speed_accuracy_taylor_green_full_linf.png"):
        drawn = (tmp_path / name).read_bytes()
        if drawn != (ROOT / "docs" / "figures" / name).read_bytes():
            pytest.fail(f"docs/figures/{name} is not what docs/make_figures.py draws: "
                        "run it and commit the figures")
