"""Shared test configuration: the published validation data the repository carries, and a
guard that keeps each test's dask threads from running into the next test."""

import threading
from pathlib import Path

import dask.threaded
import numpy as np
import pytest

#: The repository's copy of the published reference data (``tests/data/reference/README.md``
#: says where each number comes from).
REFERENCE = Path(__file__).resolve().parent / "data" / "reference"


def read_reference_csv(name):
    """One reference table as a numpy structured array; its ``#`` comment lines are skipped."""
    path = REFERENCE / name
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    return np.genfromtxt(lines, delimiter=",", names=True, dtype=None, encoding=None)


def _wait_until_idle(pool, timeout=60.0):
    """Return once every task ``pool`` already holds has finished.

    One barrier task per worker thread, queued behind whatever the pool still holds: they
    can only all meet once no thread is left running an earlier task.
    """
    workers = pool._max_workers
    barrier = threading.Barrier(workers + 1, timeout=timeout)
    for _ in range(workers):
        pool.submit(barrier.wait)
    barrier.wait()


@pytest.fixture(autouse=True)
def _no_dask_task_outlives_its_test():
    """Wait, after each test, for dask's reading threads to go quiet.

    When one task of a dask graph raises, ``compute`` raises at once but the graph's other
    tasks go on in the threaded scheduler's workers, reading netCDF through xarray. netCDF-C
    and HDF5 are not thread-safe: a later test that opens a file with ``netCDF4`` directly,
    without xarray's lock, could meet them inside the library and crash the process
    (segmentation fault or bus error, no traceback). The package's own direct opens hold
    that lock (``solver/core/netcdf_lock.py``); this keeps the tests' helpers apart as well.
    """
    yield
    pools = [dask.threaded.default_pool] if dask.threaded.default_pool else []
    pools += [p for by_size in list(dask.threaded.pools.values()) for p in by_size.values()]
    for pool in pools:
        if not pool._shutdown:
            _wait_until_idle(pool)
