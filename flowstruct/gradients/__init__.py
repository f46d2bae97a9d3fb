"""The velocity gradient tensor (VGT) of SPH particles (seed paper eqs. 27-29,
``docs/method.md`` §2).

- :mod:`~flowstruct.gradients.vgt`: the public xarray functions :func:`velocity_gradient`
  and :func:`smooth_vgt`;
- :mod:`~flowstruct.gradients.gradient`: the eq. 27 estimate, frame by frame;
- :mod:`~flowstruct.gradients.correction`: its first-order-consistent correction;
- :mod:`~flowstruct.gradients.smoothing`: the smoothing of eq. 28;
- :mod:`~flowstruct.gradients.normalise`: :func:`normalise_vgt`, eq. 29;
- :mod:`~flowstruct.gradients.search`: a frame's neighbour search (memoised by
  :mod:`~flowstruct.gradients.neighbour_cache`, periodic boxes from
  :mod:`~flowstruct.gradients.periodic`);
- :mod:`~flowstruct.gradients.vgt_loops`: the pair loops shared by the CPU and CUDA targets
  (:mod:`~flowstruct.gradients.cuda_kernels`);
- :mod:`~flowstruct.gradients.interpolate`: :func:`velocity_gradient_at`, the velocity and
  VGT at arbitrary points.
"""

from .. import api
from .interpolate import velocity_gradient_at
from .normalise import normalise_vgt
from .vgt import smooth_vgt, velocity_gradient

__all__ = api.names(__name__)
