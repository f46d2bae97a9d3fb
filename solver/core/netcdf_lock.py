"""The one lock around netCDF-C in this process.

netCDF-C, and the HDF5 library beneath it, are not thread-safe: two threads inside them at
once can crash the process (a segmentation fault, no Python traceback). xarray holds its own
lock (``NETCDF4_PYTHON_LOCK``) around every netCDF4 call it makes, dask's reading threads
included. Our direct ``netCDF4`` calls (the history writer, the readers that bypass xarray)
hold the same lock, so that they take turns with xarray's: a dask task still reading one
history in a worker thread (one left running after another task of its graph raised) can no
longer meet a writer creating the next history in the main thread.

:data:`NETCDF_LOCK` is re-entrant per thread (a locked method may call another), which
xarray's lock is not: never call xarray's readers while holding it.
"""

import functools
import threading


class _ReentrantNetcdfLock:
    """xarray's netCDF lock, taken once per thread however deeply ``with`` is nested
    (xarray imported at the first use, not with the solver)."""

    def __init__(self):
        self._lock = None
        self._held = threading.local()

    def __enter__(self):
        depth = getattr(self._held, "depth", 0)
        if depth == 0:
            if self._lock is None:
                from xarray.backends.netCDF4_ import NETCDF4_PYTHON_LOCK

                self._lock = NETCDF4_PYTHON_LOCK
            self._lock.acquire()
        self._held.depth = depth + 1
        return self

    def __exit__(self, exc_type, exc, traceback):
        self._held.depth -= 1
        if self._held.depth == 0:
            self._lock.release()
        return False


NETCDF_LOCK = _ReentrantNetcdfLock()


def holding_netcdf_lock(method):
    """Decorate ``method`` to run with :data:`NETCDF_LOCK` held."""

    @functools.wraps(method)
    def locked(*args, **kwargs):
        with NETCDF_LOCK:
            return method(*args, **kwargs)

    return locked
