"""ParaView output (``docs/guide/paraview.md``).

- :mod:`~flowstruct.export.vtk`: :func:`export_vtk`, frames and derived fields as VTU files
  and a ``.pvd`` series;
- :mod:`~flowstruct.export.vtu`: the VTU and ``.pvd`` writers;
- :mod:`~flowstruct.export.xdmf`: :func:`write_xdmf`, an XDMF view of a history;
- :mod:`~flowstruct.export.vtkhdf`: one VTKHDF file.
"""

from .vtk import export_vtk
from .xdmf import write_xdmf

__all__ = ["export_vtk", "write_xdmf"]
