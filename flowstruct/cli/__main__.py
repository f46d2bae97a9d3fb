"""``python -m flowstruct.cli``: the ``flowstruct`` console script."""

from . import main

raise SystemExit(main())
