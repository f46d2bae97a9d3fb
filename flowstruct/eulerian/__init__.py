"""Eulerian analysis of the VGT: invariants, flow classes, vortex criteria and Q-R PDFs.

- :mod:`~flowstruct.eulerian.invariants`: P, Q, R and Delta (eqs. 3-20);
- :mod:`~flowstruct.eulerian.classify`: Fig. 9's classes and Table I's topologies;
- :mod:`~flowstruct.eulerian.criteria`: vorticity, Q, lambda2, swirling strength,
  Okubo-Weiss;
- :mod:`~flowstruct.eulerian.pdf`: Q-R joint PDFs and moments (Figs. 4-7).
"""

from .. import api
from . import classify, criteria, invariants, pdf  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
