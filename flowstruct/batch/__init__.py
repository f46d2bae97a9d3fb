"""Many frames and many runs: batch reductions, sweeps and the one-pass ``analyse``.

- :mod:`~flowstruct.batch.reduce`: :func:`reduce_histories`, histories to Q-R PDFs and
  moments over eps_A in bounded memory (dask or dask.distributed);
- :mod:`~flowstruct.batch.sweep`: :func:`run_sweep`, :func:`analyse_sweep` and
  :func:`variance_trend` (Figs. 6-7);
- :mod:`~flowstruct.batch.analyse` and :mod:`~flowstruct.batch.analyse_pass`:
  ``flowstruct analyse``, one history in one pass.
"""

from .. import api
from . import analyse, reduce, sweep  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
