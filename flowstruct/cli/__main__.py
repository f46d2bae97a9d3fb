"""``python -m flowstruct.cli``: the ``flowstruct`` console script."""

from . import program

program()
