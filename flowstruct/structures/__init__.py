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

from .cores import pick_core
from .labels import label_structures
from .output import write_structures
from .properties import structure_properties
from .tracks import track_structures

__all__ = ["label_structures", "pick_core", "structure_properties", "track_structures",
           "write_structures"]
