"""The one error of a history that cannot be read as documented (``data_schema.md``).

Below every other module of :mod:`flowstruct.io`, so that the readers, the checks and the
layout can raise it without importing the modules that call them.
"""

from ..api import public


@public
class HistoryFormatError(ValueError):
    """A file that is not a particle history as documented in data_schema.md."""
