"""The history writer takes turns with xarray inside netCDF-C (solver.core.netcdf_lock).

netCDF-C is not thread-safe. CI once crashed (a segmentation fault) when a dask task, left
running in a worker thread after another task of its graph raised, read one history while
the main thread created the next with HistoryWriter. The writer now holds xarray's own lock:
while another thread holds it, the writer waits.
"""

import threading

import numpy as np
from test_history import write_example
from xarray.backends.netCDF4_ import NETCDF4_PYTHON_LOCK

from flowstruct import open_history
from solver.core.netcdf_lock import NETCDF_LOCK
from solver.core.schema import LAYOUT_COMPACT

#: Long enough for an unlocked writer to have created its small file many times over
#: (milliseconds), short enough to keep the test quick.
WAIT_SECONDS = 0.5


def test_the_writer_waits_while_xarray_holds_the_netcdf_lock(tmp_path):
    finished = threading.Event()

    def write():
        write_example(tmp_path / "waiting.nc", 2, layout=LAYOUT_COMPACT)
        finished.set()

    with NETCDF4_PYTHON_LOCK:  # as xarray holds it around a read in a dask task
        writer = threading.Thread(target=write)
        writer.start()
        assert not finished.wait(WAIT_SECONDS), "the writer ran inside netCDF-C beside xarray"
    writer.join(timeout=60)
    assert finished.is_set()
    with open_history(tmp_path / "waiting.nc") as ds:
        assert np.isfinite(ds.position.values).any()


def test_the_lock_is_reentrant_in_one_thread_and_released_after():
    with NETCDF_LOCK, NETCDF_LOCK:
        pass
    assert NETCDF4_PYTHON_LOCK.acquire(blocking=False), "NETCDF_LOCK left xarray's lock held"
    NETCDF4_PYTHON_LOCK.release()
