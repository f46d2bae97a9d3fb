"""Upper bounds on every count a user can give, and inputs that must be regular files.

One table for the solver's and the analysis toolkit's command lines and for the Python
functions behind them (``flowstruct.batch.reduce_histories``, ``flowstruct.qr_pdf``,
``flowstruct.smooth_vgt``): a count beyond its bound is refused before any work starts,
with one line naming the option or parameter, the value and the bound. The bounds are far
above any useful value (the paper, "Flow Structure Detection with Smoothed Particle
Hydrodynamics", smooths with one pass of eq. 28 and bins the Q-R plane of Figs. 4-6 in
about 100 x 100 cells); what they stop is work that cannot finish or memory that cannot
be had. The table is documented in ``docs/method.md`` (*Input bounds*).

Input files are refused unless they are regular files (:func:`regular_file`), before
they are opened: a FIFO would block the reader forever, ``/dev/zero`` never ends, and a
folder is not a file. Pure Python (``os``, ``stat``), importable anywhere.
"""

from __future__ import annotations

import operator
import os
import stat

#: Largest scene file read (bytes): the bundled scenes are about 2 kB.
MAX_SCENE_BYTES = 1_000_000
#: Smoothing passes of eq. 28 (``--iterations``; each pass costs one neighbour sum; the
#: stability tests of tests/flowstruct_tests/test_vgt_extremes.py take 200).
MAX_ITERATIONS = 1000
#: Bins along each axis of the Q-R plane (``--bins``; qr_pdf's ``bins``): a 1000 x 1000
#: histogram is 8 MB of counts per eps_A and history.
MAX_BINS = 1000
#: Smoothing coefficients in one reduction (``--eps-A``): each one is a whole chain.
MAX_EPS_VALUES = 64
#: Worker processes of a local dask.distributed cluster (``--workers``).
MAX_WORKERS = 256
#: Threads of one dask worker (``--threads-per-worker``). The solver's ``--threads`` is
#: bounded lower, by numba's thread count (the cores, ``NUMBA_NUM_THREADS``), and a frame
#: index (``--frame``, ``--frames``) by the history's frame count.
MAX_THREADS = 1024
#: The smallest structure kept, in particles (``structures --min-particles``).
MAX_MIN_PARTICLES = 10**9
#: Runs of one sweep (``sweep --param``: the product of the value counts).
MAX_SWEEP_RUNS = 1000
#: Cells of the analysis' neighbour grid over a history's domain (of edge one kernel
#: support, 2 h): a smoothing length so small that the grid would be larger is corrupt
#: (the cell index alone would take 8 bytes a cell; 1e8 cells hold about 1e9 particles).
MAX_GRID_CELLS = 10**8

#: The table: option -> (bound, constant's name), as ``--help`` and the docs state it
#: (``docs/method.md``, *Input bounds*; a test checks that they agree).
LIMITS = {
    "--iterations": (MAX_ITERATIONS, "MAX_ITERATIONS"),
    "--bins": (MAX_BINS, "MAX_BINS"),
    "--eps-A": (MAX_EPS_VALUES, "MAX_EPS_VALUES"),
    "--workers": (MAX_WORKERS, "MAX_WORKERS"),
    "--threads-per-worker": (MAX_THREADS, "MAX_THREADS"),
    "--min-particles": (MAX_MIN_PARTICLES, "MAX_MIN_PARTICLES"),
    "--param": (MAX_SWEEP_RUNS, "MAX_SWEEP_RUNS"),
    "scene file": (MAX_SCENE_BYTES, "MAX_SCENE_BYTES"),
    "grid cells": (MAX_GRID_CELLS, "MAX_GRID_CELLS"),
}


def check_count(name, value, upper, lower=0):
    """``value`` as an int in ``[lower, upper]``, else one ValueError line naming ``name``
    (an option such as ``--bins`` or a parameter such as ``bins``), the value and the
    bound. Booleans and non-integers are refused too."""
    try:
        if isinstance(value, bool):
            raise TypeError
        number = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} {value!r}: expected an integer from {lower} to "
                         f"{upper}") from None
    if not lower <= number <= upper:
        raise ValueError(f"{name} {number}: expected an integer from {lower} to {upper} "
                         f"(the bound of {name}, solver.core.limits)")
    return number


def bound_text(option):
    """``"at most N"`` for an option's ``--help`` text, from :data:`LIMITS`."""
    return f"at most {LIMITS[option][0]}"


_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def regular_file(path, what="input", max_bytes=None, error=ValueError):
    """``os.stat`` of ``path`` (following links), refused unless it is a regular file of
    at most ``max_bytes`` bytes; nothing is opened, so a FIFO cannot block.

    Raises FileNotFoundError for a missing path, else ``error`` (one line naming the
    path, what it is and what was expected).
    """
    path = os.fspath(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what} file") from None
    except OSError as err:
        raise error(f"{path}: cannot be examined ({err.strerror or err}): expected a "
                    f"{what} file") from None
    if not stat.S_ISREG(info.st_mode):
        kind = next((name for test, name in _KINDS if test(info.st_mode)), "not a file")
        raise error(f"{path}: is {kind}, not a regular file: expected a {what} file")
    if max_bytes is not None and info.st_size > max_bytes:
        raise error(f"{path}: {info.st_size} bytes, over the {max_bytes}-byte bound of a "
                    f"{what} file (solver.core.limits)")
    return info
