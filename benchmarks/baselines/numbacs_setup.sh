#!/usr/bin/env bash
# Install numbacs 0.2.0, the LAVD baseline of benchmarks/lavd_numbacs.py, into a throwaway
# venv. Idempotent. Never a dependency of the project.
#
#   bash benchmarks/baselines/numbacs_setup.sh         # venv at .baselines/numbacs-venv
#   VENV=DIR PYTHON=python3.11 bash benchmarks/baselines/numbacs_setup.sh
#
# numbacs needs Python < 3.12. Its dependency numbalsoda (the ODE integrator of
# numbacs.integration) builds only with a Fortran compiler; the comparison does not use it
# (the flow map comes from flowstruct.advect, the vorticity is the double gyre's exact one),
# so numbacs is installed without its dependencies and with those its diagnostics
# (lavd_grid_2D) and extraction (rotcohvrt) modules import.
# Run it from the project root (.baselines/ is git-ignored).
set -euo pipefail
VENV=${VENV:-.baselines/numbacs-venv}
PY=${PYTHON:-python3}

if ! { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c \
        "import numbacs.diagnostics, numbacs.extraction" 2>/dev/null; }; then
    [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
    "$VENV/bin/pip" install numba scipy contourpy "interpolation>=2.2.6" packaging
    "$VENV/bin/pip" install --no-deps "numbacs==0.2.0"
fi
"$VENV/bin/python" -c "import numbacs.diagnostics, numbacs.extraction; print('numbacs ok')"
