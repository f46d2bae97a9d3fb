"""Running a few lines under numba's CUDA simulator, in a child process.

``NUMBA_ENABLE_CUDASIM=1`` must be set before numba is imported, and the rest of the suite
needs real numba compilation, so a test that checks a CUDA kernel runs it in one child
process (once per test file: its start-up, about 2 s, is the larger share) and reads back
the arrays the child saved.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

#: What the child's script starts with: the repository, tests/ and this folder importable.
PRELUDE = f"""
import sys
sys.path[:0] = [{str(REPO)!r}, {str(REPO / "tests")!r}, {str(Path(__file__).parent)!r}]
import numpy as np
"""


def run_simulated(script, out, timeout=300):
    """Run ``script`` (source; ``OUT`` is the path it saves an .npz to) under the
    simulator; returns the saved arrays as a dict."""
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    source = PRELUDE + f"OUT = {str(out)!r}\n" + textwrap.dedent(script)
    proc = subprocess.run([sys.executable, "-c", source], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, check=False)
    assert proc.returncode == 0, f"simulated run failed:\n{proc.stdout}\n{proc.stderr[-4000:]}"
    with np.load(out) as saved:
        return dict(saved)
