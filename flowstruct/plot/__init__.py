"""Figures (matplotlib; every function returns a Figure, none calls ``plt.show()``).

- :mod:`~flowstruct.plot.eulerian`: the Q-R PDFs, variance trends and flow classes of
  Figs. 4-7 and 9 (:func:`plot_qr_pdf`, :func:`plot_pdf_grid`, :func:`plot_variance`,
  :func:`plot_flow_classes`);
- :mod:`~flowstruct.plot.lagrangian`: the Lagrangian figures (Figs. 10-15) and FTLE fields;
- :mod:`~flowstruct.plot.structures`: :func:`plot_structure_tracks`;
- :mod:`~flowstruct.plot.style`: the style shared by every figure.

The Eulerian figures and :func:`plot_structure_tracks` are importable from here
(``flowstruct.plot.plot_qr_pdf``), as they were before the figures had subpackages.
"""

from . import lagrangian, structures, style
from ..eulerian.pdf import delta_zero_curve  # noqa: F401  (as before the split)
from .eulerian import CLASS_COLOURS, plot_flow_classes, plot_pdf_grid, plot_qr_pdf, plot_variance
from .structures import plot_structure_tracks
from .style import decade_colorbar, fitted_limits, view_plane  # noqa: F401  (as before)

__all__ = ["CLASS_COLOURS", "plot_flow_classes", "plot_pdf_grid", "plot_qr_pdf",
           "plot_structure_tracks", "plot_variance"]
