"""Shared test configuration: where the published validation data lives."""

import os
from pathlib import Path

#: ``shared/reference`` beside the repository (as laid out for development and CI);
#: ``FLOWSTRUCT_REFERENCE`` overrides it.
REFERENCE = Path(os.environ.get(
    "FLOWSTRUCT_REFERENCE",
    Path(__file__).resolve().parents[1].parent / "shared" / "reference"))
