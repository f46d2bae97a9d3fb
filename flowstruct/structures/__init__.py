"""Flow structures as objects (``docs/method.md`` §7).

- :mod:`~flowstruct.structures.cores`: :func:`pick_core`, a structure's core particle chosen
  from the classification (section IV);
- :mod:`~flowstruct.structures.labels`: :func:`label_structures`, connected structures per
  frame;
- :mod:`~flowstruct.structures.properties`: :func:`structure_properties`;
- :mod:`~flowstruct.structures.tracks`: :func:`track_structures`, structures followed in
  time;
- :mod:`~flowstruct.structures.output`: :func:`write_structures` (``flowstruct structures``).
"""

from .. import api
from . import cores, labels, output, properties, tracks  # noqa: F401  (declare the names)

globals().update(api.objects(__name__))
__all__ = api.names(__name__)
