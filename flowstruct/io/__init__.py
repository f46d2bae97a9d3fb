"""Reading and writing particle histories (``data_schema.md``).

- :mod:`~flowstruct.io.history`: :func:`open_history`, any supported format, checked on
  opening (the solver's netCDF: :mod:`~flowstruct.io.netcdf`);
- :mod:`~flowstruct.io.arrays`: :func:`from_arrays`, a history built from in-memory arrays;
- :mod:`~flowstruct.io.dataset`: the presented Dataset's one layout;
- :mod:`~flowstruct.io.errors`: :class:`HistoryFormatError`;
- :mod:`~flowstruct.io.history_layout`: the lazy view of a history's on-disk layout;
- :mod:`~flowstruct.io.checks`: the checks of inputs (files, runs, analysis parameters)
  and the guarded writing of outputs;
- :mod:`~flowstruct.io.readers`: other codes' output (PySPH, DualSPHysics, VTK XML);
- :mod:`~flowstruct.io.convert`: :func:`write_history`, any readable input as a history;
- :mod:`~flowstruct.io.classes_file`: the per-particle classes file of ``flowstruct analyse``.
"""

from .. import api
from . import arrays, convert, errors, history, readers  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
