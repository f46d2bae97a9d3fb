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

from . import analytic_flows, ftle
from .analytic_flows import advect, double_gyre, linear_flow
from .ftle import ftle_field, ftle_from_flow_map
from .lavd import lavd, lavd_eddies
from .pairs import (
    group_invariants,
    group_vgt,
    make_pairs,
    pair_ftle,
    pair_separation,
    relative_dispersion,
)

__all__ = ["advect", "double_gyre", "ftle_field", "ftle_from_flow_map", "group_invariants",
           "group_vgt", "lavd", "lavd_eddies", "linear_flow", "make_pairs", "pair_ftle",
           "pair_separation", "relative_dispersion"]
