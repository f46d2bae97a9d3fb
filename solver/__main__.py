"""``python -m solver``: see :mod:`solver.cli`."""

import sys

try:
    from .cli import main

    code = main()
except KeyboardInterrupt:  # Ctrl-C while Python imports the solver
    code = 130
sys.exit(code)
