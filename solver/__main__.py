"""``python -m solver``: see :mod:`solver.cli`."""

import os
import signal
import sys

try:
    from .cli import exit_process, main

    try:
        code = main()
    finally:
        # The command is over (also after argparse's SystemExit): the interpreter,
        # finalising, puts SIGINT's default action back, and a Ctrl-C then would end the
        # process by SIGINT (status -2) instead of the command's status.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_process(code)
except KeyboardInterrupt:  # Ctrl-C while Python imports the solver
    print("\ninterrupted", file=sys.stderr, flush=True)
    os._exit(130)  # see solver.cli.exit_process
