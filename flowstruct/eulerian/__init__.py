"""Eulerian analysis of the VGT: invariants, flow classes, vortex criteria and Q-R PDFs.

- :mod:`~flowstruct.eulerian.invariants`: P, Q, R and Delta (eqs. 3-20);
- :mod:`~flowstruct.eulerian.classify`: Fig. 9's classes and Table I's topologies;
- :mod:`~flowstruct.eulerian.criteria`: vorticity, Q, lambda2, swirling strength,
  Okubo-Weiss;
- :mod:`~flowstruct.eulerian.pdf`: Q-R joint PDFs and moments (Figs. 4-7).
"""

from . import criteria
from .classify import classify_flow, classify_topology, trapping_region
from .criteria import lambda2, okubo_weiss, q_criterion, swirling_strength, vorticity
from .invariants import invariants
from .pdf import delta_zero_curve, qr_moments, qr_pdf

__all__ = ["classify_flow", "classify_topology", "delta_zero_curve", "invariants", "lambda2",
           "okubo_weiss", "q_criterion", "qr_moments", "qr_pdf", "swirling_strength",
           "trapping_region", "vorticity"]
