"""Other codes' particle output as flowstruct Datasets: PySPH and DualSPHysics.

:func:`open_pysph` (:mod:`.pysph`) and :func:`open_dualsphysics` (:mod:`.dualsphysics`)
return the Dataset that :func:`flowstruct.open_history` gives (``data_schema.md``, "Other
codes' output": dimensions ``time``, ``particle``, ``space``; ``kind`` 0 fluid / 1
boundary; attributes ``kernel``, ``smoothing_length``, ``dimension``, ``spacing``), so
everything downstream (VGT, invariants, classes, Q-R PDFs, VTK export) runs on it
unchanged. :func:`read_legacy_vtk` (:mod:`.legacy_vtk`) is the parser of PartVTK's legacy
binary VTK files. :func:`open_vtk_xml` (:mod:`.vtk_xml`) reads VTK XML particle series
(``.vtu``/``.vtp``/``.pvd``: SPHinXsys, GPUSPH, flowstruct export-vtk), and
:mod:`.detect` tells the formats apart from the files' contents for
:func:`flowstruct.open_history`. DualSPHysics' own ``.bi4`` output is read by
:func:`open_dualsphysics` too (:mod:`.dualsphysics_bi4`, on the JBinaryData parser
:mod:`.bi4`, whose :func:`is_bi4` is a cheap magic-bytes check).

Both read lazily: at opening, only the first output file is read (for the particle ids,
masses, kinds and the constants), plus, for PySPH, each file's header (its time and, for
HDF5, array sizes; no particle data). Every frame is a :func:`dask.delayed` read of its
own file(s), so nothing else is read until computed, one file per frame task.

Bad input is refused with a :class:`~flowstruct.io.errors.HistoryFormatError` that names the
file and what was wrong; a set of files with a missing output time or an unreadable
(e.g. truncated) file raises :class:`IncompleteOutputError` unless
``allow_partial=True``, in which case it is reported as a warning and the readable frames
are used. PySPH ``.npz`` files are read without unpickling arbitrary objects unless
``allow_pickle=True`` (:func:`open_pysph`).
"""

from ._common import IncompleteOutputError
from .bi4 import is_bi4, read_bi4_array, read_bi4_structure
from .dualsphysics import DSPH_TYPE_FLUID, open_dualsphysics
from .dualsphysics_bi4 import open_dualsphysics_bi4
from .legacy_vtk import read_legacy_vtk
from .pysph import PYSPH_DEFAULT_KERNEL, PYSPH_KERNELS, PickleRequiredError, open_pysph
from .vtk_xml import open_vtk_xml

__all__ = [
    "DSPH_TYPE_FLUID",
    "PYSPH_DEFAULT_KERNEL",
    "PYSPH_KERNELS",
    "IncompleteOutputError",
    "PickleRequiredError",
    "is_bi4",
    "open_dualsphysics",
    "open_dualsphysics_bi4",
    "open_pysph",
    "open_vtk_xml",
    "read_bi4_array",
    "read_bi4_structure",
    "read_legacy_vtk",
]
