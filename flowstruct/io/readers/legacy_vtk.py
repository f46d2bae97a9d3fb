"""A reader of legacy binary VTK point files, as DualSPHysics' PartVTK writes them.

meshio (5.3) does not read legacy ``POLYDATA``, which is what PartVTK writes
(``JSpVtkData::SaveVtk``), so this small parser does: ``BINARY`` (big-endian) data,
``POINTS``, cell sections (skipped), ``POINT_DATA`` with ``SCALARS``, ``VECTORS`` and
``FIELD`` arrays (the VTK file-format specification, "Simple Legacy Formats").
"""

from __future__ import annotations

import numpy as np

from ..errors import HistoryFormatError

__all__ = ["read_legacy_vtk"]

#: Legacy VTK data type -> numpy dtype; binary legacy VTK is big-endian.
_VTK_TYPES = {"float": ">f4", "double": ">f8", "int": ">i4", "unsigned_int": ">u4",
              "short": ">i2", "unsigned_short": ">u2", "char": ">i1", "unsigned_char": ">u1",
              "long": ">i8", "unsigned_long": ">u8", "vtkidtype": ">i8"}

_CELL_SECTIONS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS", "CELLS")

#: Sections after which nothing flowstruct needs follows.
_TRAILING_SECTIONS = ("CELL_DATA", "METADATA", "INFORMATION", "NAME")


class _Cursor:
    """The bytes of one legacy VTK file, read line by line or block by block."""

    def __init__(self, path, data):
        self.path, self.data, self.at = path, data, 0

    def line(self):
        """The next non-empty text line, stripped; None at the end of the file."""
        while True:
            end = self.data.find(b"\n", self.at)
            if end < 0:
                if self.at >= len(self.data):
                    return None
                end = len(self.data)
            text = self.data[self.at:end].decode("latin-1").strip()
            self.at = end + 1
            if text:
                return text

    def block(self, count, vtk_type, what):
        """``count`` binary values of ``vtk_type``, as float64 (floats) or int64."""
        if vtk_type.lower() not in _VTK_TYPES:
            raise HistoryFormatError(
                f"{self.path}: unsupported VTK data type {vtk_type!r} in {what}")
        dtype = np.dtype(_VTK_TYPES[vtk_type.lower()])
        size = count * dtype.itemsize
        if self.at + size > len(self.data):
            raise HistoryFormatError(
                f"{self.path}: truncated: {what} needs {size} bytes at byte {self.at}, the "
                f"file ends at {len(self.data)}")
        values = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.at)
        self.at += size
        return values.astype(np.float64 if dtype.kind == "f" else np.int64)


def read_legacy_vtk(path):
    """Points and point data of a legacy binary VTK file (as DualSPHysics' PartVTK writes).

    meshio (5.3) does not read legacy ``POLYDATA``, which is what PartVTK writes
    (``JSpVtkData::SaveVtk``), so this small parser does: ``BINARY`` (big-endian) data,
    ``POINTS``, cell sections (skipped), ``POINT_DATA`` with ``SCALARS``, ``VECTORS`` and
    ``FIELD`` arrays.

    Returns
    -------
    points : ndarray (n, 3) float64
    point_data : dict name -> ndarray (n,) or (n, components)
    """
    with open(path, "rb") as f:
        cursor = _Cursor(path, f.read())
    _read_header(cursor)
    state = {"points": None, "n_points": None, "point_data": {}}
    while True:
        text = cursor.line()
        if text is None or not _read_section(cursor, text, state):
            break
    if state["points"] is None:
        raise HistoryFormatError(f"{path}: no POINTS section")
    return state["points"], state["point_data"]


def _read_header(cursor):
    """The version line, the title, ``BINARY`` and the ``DATASET`` line."""
    path = cursor.path
    header = cursor.line()
    if header is None or not header.lower().startswith("# vtk datafile"):
        raise HistoryFormatError(f"{path}: not a legacy VTK file (first line {header!r})")
    cursor.line()  # title
    encoding = (cursor.line() or "").upper()
    if encoding != "BINARY":
        raise HistoryFormatError(f"{path}: {encoding or 'no'} encoding; only BINARY legacy "
                                 "VTK (as PartVTK writes) is read")
    dataset = cursor.line() or ""
    if not dataset.upper().startswith("DATASET"):
        raise HistoryFormatError(f"{path}: expected a DATASET line, got {dataset!r}")


def _count(cursor, words, index):
    """Word ``index`` of a section line as a count (a whole number >= 0)."""
    try:
        value = int(words[index])
    except (IndexError, ValueError):
        value = -1
    if value < 0:
        found = repr(words[index]) if index < len(words) else "nothing"
        raise HistoryFormatError(f"{cursor.path}: {' '.join(words)[:60]!r}: expected a count "
                                 f"(a whole number >= 0) as word {index + 1}, found {found}")
    return value


def _word(cursor, words, index, what):
    """Word ``index`` of a section line (a name or a data type), which must be there."""
    if index >= len(words):
        raise HistoryFormatError(f"{cursor.path}: {' '.join(words)[:60]!r}: expected "
                                 f"{what} as word {index + 1}")
    return words[index]


def _points_known(cursor, n_points, section):
    """The number of points, which point data needs: POINTS must have come first."""
    if n_points is None:
        raise HistoryFormatError(f"{cursor.path}: {section} before POINTS; expected the "
                                 "POINTS section first (it gives the number of points)")
    return n_points


def _read_section(cursor, text, state):
    """Read the section that starts with the line ``text`` into ``state``.

    Returns False where the rest of the file holds nothing flowstruct needs.
    """
    words = text.split()
    key = words[0].upper()
    n_points, point_data = state["n_points"], state["point_data"]
    if key == "POINTS":
        state["n_points"] = n_points = _count(cursor, words, 1)
        state["points"] = cursor.block(3 * n_points, _word(cursor, words, 2, "a data type"),
                                       "POINTS").reshape(n_points, 3)
    elif key in _CELL_SECTIONS:
        cursor.block(_count(cursor, words, 2), "int", key)
    elif key == "CELL_TYPES":
        cursor.block(_count(cursor, words, 1), "int", key)
    elif key == "POINT_DATA":
        count = _count(cursor, words, 1)
        if n_points is not None and count != n_points:
            raise HistoryFormatError(
                f"{cursor.path}: POINT_DATA {words[1]} != POINTS {n_points}")
    elif key == "SCALARS":
        name = _word(cursor, words, 1, "a name")
        point_data[name] = _read_scalars(
            cursor, words, _points_known(cursor, n_points, f"SCALARS {name}"))
    elif key in ("VECTORS", "NORMALS"):
        name = _word(cursor, words, 1, "a name")
        n = _points_known(cursor, n_points, f"{key} {name}")
        point_data[name] = cursor.block(
            3 * n, _word(cursor, words, 2, "a data type"), f"{key} {name}").reshape(n, 3)
    elif key == "FIELD":
        point_data.update(_read_field(cursor, words))
    elif key in _TRAILING_SECTIONS:
        return False
    else:
        raise HistoryFormatError(f"{cursor.path}: unexpected VTK section {text[:40]!r}")
    return True


def _read_scalars(cursor, words, n_points):
    """``SCALARS name type [components]`` and its optional ``LOOKUP_TABLE`` line."""
    components = _count(cursor, words, 3) if len(words) > 3 else 1
    vtk_type = _word(cursor, words, 2, "a data type")
    following = cursor.at
    peek = cursor.line()
    if peek is None or not peek.upper().startswith("LOOKUP_TABLE"):
        cursor.at = following  # no lookup table: the data starts here
    values = cursor.block(n_points * components, vtk_type, f"SCALARS {words[1]}")
    if components == 1:
        return values.reshape(n_points, components).squeeze(axis=1)
    return values.reshape(n_points, components)


def _read_field(cursor, words):
    """The arrays of ``FIELD name count``: one ``name components tuples type`` each."""
    arrays = {}
    for _ in range(_count(cursor, words, 2)):
        spec = cursor.line()
        if spec is None:
            raise HistoryFormatError(f"{cursor.path}: truncated in FIELD {words[1]}")
        spec = spec.split()
        name, vtk_type = spec[0], _word(cursor, spec, 3, "a data type")
        components, count = _count(cursor, spec, 1), _count(cursor, spec, 2)
        values = cursor.block(components * count, vtk_type, f"field {name}")
        arrays[name] = values if components == 1 else values.reshape(count, components)
    return arrays
