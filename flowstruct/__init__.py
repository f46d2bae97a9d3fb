"""flowstruct: flow-structure analysis of SPH particle histories.

Particle histories written by the solver (see ``data_schema.md``) are read with
:func:`open_history` into an :class:`xarray.Dataset` with dimensions ``time``,
``particle`` and ``space``; :func:`from_arrays` builds the same Dataset from
in-memory arrays.
"""

from .io import HistoryFormatError, from_arrays, open_history

__all__ = ["HistoryFormatError", "from_arrays", "open_history"]
