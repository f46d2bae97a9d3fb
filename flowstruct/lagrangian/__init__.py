"""Lagrangian measures (seed paper section IV, ``docs/method.md`` §5-§7).

- :mod:`~flowstruct.lagrangian.pairs`: pairs, relative dispersion (eq. 30), pair FTLE
  (eq. 31) and a marked group's invariants (Figs. 12, 14);
- :mod:`~flowstruct.lagrangian.ftle`: FTLE fields from the particles' own flow map;
- :mod:`~flowstruct.lagrangian.lavd`: the Lagrangian-averaged vorticity deviation and its
  eddies;
- :mod:`~flowstruct.lagrangian.analytic_flows`: closed-form flows (double gyre, linear
  flows) and their advection, the known answers of the FTLE tests;
- :mod:`~flowstruct.lagrangian.time_window`: a time's frame, or a clear refusal.
"""

from .. import api
from . import analytic_flows, ftle, lavd, pairs  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
