"""``python -m flowstruct.cli``: the ``flowstruct`` console script."""

import os
import sys

from . import main

code = main()
if code == 130:
    # After Ctrl-C, at once (see solver.cli.exit_process: under ``python -m`` an interrupt
    # that passed through exec'd code would end the process by SIGINT instead of 130).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
raise SystemExit(code)
