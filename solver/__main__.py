"""``python -m solver``: see :mod:`solver.cli`."""

import os
import sys

try:
    from .cli import exit_process, main

    exit_process(main())
except KeyboardInterrupt:  # Ctrl-C while Python imports the solver
    print("\ninterrupted", file=sys.stderr, flush=True)
    os._exit(130)  # see solver.cli.exit_process
