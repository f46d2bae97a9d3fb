"""The particle history passes the IOOS compliance checker for CF-1.11 with no issue at all."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_history import write_example

CHECKER = Path(sys.executable).parent / "compliance-checker"

pytestmark = [
    pytest.mark.skipif(
        importlib.util.find_spec("compliance_checker") is None,
        reason="compliance-checker is not installed (pip install compliance-checker)",
    ),
    pytest.mark.skipif(
        not CHECKER.exists(), reason=f"no compliance-checker executable at {CHECKER}"
    ),
]


def check_cf(path, report):
    """Run ``compliance-checker -t cf:1.11`` on ``path``; return its JSON report for it."""
    result = subprocess.run(
        [str(CHECKER), "-t", "cf:1.11", "-f", "json_new", "-o", str(report), str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert report.exists(), f"compliance-checker wrote no report:\n{result.stdout}\n{result.stderr}"
    assert result.returncode == 0, f"compliance-checker failed:\n{result.stdout}\n{result.stderr}"
    (entry,) = json.loads(report.read_text()).values()
    return entry["cf:1.11"]


def issues(cf_report):
    """Every message of every check that did not score full points, with its priority."""
    found = []
    for priority in ("high_priorities", "medium_priorities", "low_priorities"):
        for check in cf_report.get(priority, []):
            scored, possible = check["value"]
            if scored < possible or check["msgs"]:
                found.append(f"{priority}: {check['name']}: {check['msgs']}")
    return found


@pytest.mark.parametrize(
    ("dimension", "precision", "layout"),
    [(2, "float64", "frames"), (3, "float64", "frames"), (3, "float32", "frames"),
     (2, "float64", "compact"), (3, "float64", "compact")],
)
def test_history_passes_cf_checker(tmp_path, dimension, precision, layout):
    # The example has particles born at frame 5 and one removed at frame 14, parents,
    # all three particle kinds and gravity; compressed, checksummed, chunked by frame. The
    # compact layout: time(obs), walls' position and velocity in frame 0 only.
    path = tmp_path / f"history_{dimension}d_{precision}_{layout}.nc"
    write_example(path, dimension, precision=precision, parent=True, layout=layout)
    report = check_cf(path, tmp_path / "report.json")
    assert not report.get("errors"), report["errors"]  # checks that crashed
    assert issues(report) == []
    assert (report["high_count"], report["medium_count"], report["low_count"]) == (0, 0, 0)
    assert report["scored_points"] == report["possible_points"]
