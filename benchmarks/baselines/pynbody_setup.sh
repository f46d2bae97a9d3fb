#!/usr/bin/env bash
# Install pynbody 2.8, the analysis baseline of benchmarks/analysis_throughput.py, into a
# throwaway venv, and check its pair sums on a linear field. Idempotent.
#
#   bash benchmarks/baselines/pynbody_setup.sh         # venv at .baselines/pynbody-venv
#   VENV=DIR PYTHON=python3.11 bash benchmarks/baselines/pynbody_setup.sh
#
# Run it from the project root (.baselines/ is git-ignored).
set -euo pipefail
VENV=${VENV:-.baselines/pynbody-venv}
PY=${PYTHON:-python3}

if ! { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import pynbody, numba" 2>/dev/null; }; then
    [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
    "$VENV/bin/pip" install "pynbody==2.8.0" "numba==0.68.1"
fi
"$VENV/bin/python" benchmarks/pynbody_vgt.py --check
