#!/usr/bin/env bash
# Install PySPH 1.0b2 (Cython backend with OpenMP, CPU) into a throwaway venv, as the speed and
# accuracy baseline the benchmarks compare against side by side. Idempotent.
#
#   bash benchmarks/baselines/pysph_setup.sh          # venv at .baselines/pysph-venv
#   VENV=DIR PYTHON=python3.11 bash benchmarks/baselines/pysph_setup.sh
#
# Run it from the project root (.baselines/ is git-ignored). Tested with CPython 3.11 and
# gcc/g++ 12 (libgomp) on Debian 12, 2 cores: about 4 minutes, once.
#
# Why it looks like this:
# - PySPH ships only source distributions, and every release is a pre-release, hence --pre.
# - Its build compiles about 20 Cython/C++ extensions with -fopenmp.
# - At run time PySPH generates and compiles a Cython module per problem (into
#   $HOME/.pysph/source/), so Cython and a C++ compiler must stay installed.
# - The run-time dependencies are pinned to the versions tested together.
set -euo pipefail
VENV=${VENV:-.baselines/pysph-venv}
PY=${PYTHON:-python3}

installed() {
    "$VENV/bin/python" - <<'PYEOF'
import pysph, compyle, cyarray, Cython, numpy, h5py, matplotlib
assert pysph.__version__ == "1.0b2", pysph.__version__
from pysph.base import omp_threads  # built only when the OpenMP test compile succeeded
print("pysph", pysph.__version__, "compyle", compyle.__version__, "Cython", Cython.__version__,
      "numpy", numpy.__version__, "h5py", h5py.__version__)
PYEOF
}

if [ -x "$VENV/bin/python" ] && installed 2>/dev/null; then
    echo "PySPH already installed in $VENV"
    exit 0
fi

[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/pip" install --upgrade "pip==26.3" "setuptools==84.2.1" "wheel==0.48.0"
"$VENV/bin/pip" install "numpy==2.4.6" "Cython==3.3.2" "compyle==0.9.1" "cyarray==1.2" \
    "mako==1.4.3" "pytools==2026.1.1" "Beaker==1.14.1" "h5py==3.16.0" "matplotlib==3.11.2"
# Build isolation on purpose: without it, and without cyarray in the build environment, the
# build stops at "'cyarray/carray.pxd' not found".
"$VENV/bin/pip" install --pre "pysph==1.0b2"
installed
