"""Many frames and many runs: batch reductions, sweeps and the one-pass ``analyse``.

- :mod:`~flowstruct.batch.reduce`: :func:`reduce_histories`, histories to Q-R PDFs and
  moments over eps_A in bounded memory (dask or dask.distributed);
- :mod:`~flowstruct.batch.sweep`: :func:`run_sweep`, :func:`analyse_sweep` and
  :func:`variance_trend` (Figs. 6-7);
- :mod:`~flowstruct.batch.analyse` and :mod:`~flowstruct.batch.reduce.analyse_pass`:
  ``flowstruct analyse``, one history in one pass.
"""

from .reduce import close_client, make_client, reduce_histories, summary_table, write_netcdf
from .sweep import analyse_sweep, run_sweep, variance_trend

__all__ = ["analyse_sweep", "close_client", "make_client", "reduce_histories", "run_sweep",
           "summary_table", "variance_trend", "write_netcdf"]
