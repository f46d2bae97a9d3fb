"""ParaView output (``docs/guide/paraview.md``).

- :mod:`~flowstruct.export.vtk`: :func:`export_vtk`, frames and derived fields as VTU files
  and a ``.pvd`` series;
- :mod:`~flowstruct.export.vtu`: the VTU and ``.pvd`` writers;
- :mod:`~flowstruct.export.xdmf`: :func:`write_xdmf`, an XDMF view of a history;
- :mod:`~flowstruct.export.vtkhdf`: one VTKHDF file.
"""

from .. import api
from . import vtk, xdmf  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
