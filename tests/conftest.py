"""Shared test configuration: the published validation data the repository carries."""

from pathlib import Path

import numpy as np

#: The repository's copy of the published reference data (``tests/data/reference/README.md``
#: says where each number comes from).
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"


def read_reference_csv(name):
    """One reference table as a numpy structured array; its ``#`` comment lines are skipped."""
    path = REFERENCE / name
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    return np.genfromtxt(lines, delimiter=",", names=True, dtype=None, encoding=None)
