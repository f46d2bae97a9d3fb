"""DualSPHysics' binary format JBinaryData (``Part_XXXX.bi4``, ``Part_Head.ibi4``) in numpy.

DualSPHysics writes its particle output as JBinaryData files: a tree of *items*, each with
named scalar *values* and named typed *arrays*. This module parses that tree without
reading the arrays' contents (:func:`read_bi4_structure`, a few hundred bytes per file) and
reads one array at a time on request (:func:`read_bi4_array`, one :func:`numpy.fromfile`).
It is written from the format as the DualSPHysics sources define it
(<https://github.com/DualSPHysics/DualSPHysics>, LGPL 2.1; no code is copied):

- ``src/source/JBinaryData.h``: the type codes (``JBinaryDataDef::TpData``), the 64-byte
  file head (``StHeadFmtBin``: a 60-character title ``"#FileJBD <code>"`` padded with
  spaces and ending ``'\\n'`` at byte 58, then ``byteorder`` (0 little-endian, 1
  big-endian, +10 when ``si64``), ``si64``, two unused bytes) and the layout of an item;
- ``src/source/JBinaryData.cpp``: ``InItemBase`` / ``OutItemBase`` (an item: uint32 size
  of its definition, then the strings ``"\\nITEM\\n"``, name, bool hide, bool hidevalues,
  fmtfloat, fmtdouble, uint32 number of arrays, of items and size of the values),
  ``SaveValues`` / ``OutValue`` (``"\\nVALUES"``, uint32 count, then name, int32 type
  and the value), ``InArrayBase`` / ``OutArrayBase`` (uint32 size of the definition,
  ``"\\nARRAY"``, name, bool hide, int32 type, count and byte size, uint32 or, with
  ``si64``, uint64), ``InStr`` (uint32 length and the bytes), ``InBool`` (an int32) and
  ``ReadItem`` (values, then arrays, then child items, depth first);
- ``src/source/JPartDataBi4.cpp`` and ``JPartDataHead.cpp``: what DualSPHysics stores
  (see :mod:`flowstruct.io.readers.dualsphysics_bi4`).

:func:`is_bi4` is the cheap check (the magic title) that format detection can call.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import HistoryFormatError

__all__ = ["BI4_MAGIC", "Bi4Array", "Bi4Item", "is_bi4", "read_bi4_array",
           "read_bi4_structure"]

#: The start of every JBinaryData file's title (``JBinaryData::MakeFileHead``).
BI4_MAGIC = b"#FileJBD "
_HEAD_SIZE = 64

#: ``JBinaryDataDef::TpData`` -> (numpy scalar type, components). Bool is an int32
#: (``SizeOfType``); text (1) is a run of strings and has no fixed size.
BI4_TYPES = {
    2: ("i4", 1), 3: ("i1", 1), 4: ("u1", 1), 5: ("i2", 1), 6: ("u2", 1), 7: ("i4", 1),
    8: ("u4", 1), 9: ("i8", 1), 10: ("u8", 1), 11: ("f4", 1), 12: ("f8", 1),
    20: ("i4", 3), 21: ("u4", 3), 22: ("f4", 3), 23: ("f8", 3),
}
_TEXT = 1
_BOOL = 2


@dataclass(frozen=True)
class Bi4Array:
    """One array of an item: its type code, element count and where its data lies."""

    name: str
    type: int
    count: int
    offset: int
    nbytes: int


@dataclass
class Bi4Item:
    """One item of the tree: its values, arrays (not read) and child items, by name."""

    name: str
    values: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)
    items: dict = field(default_factory=dict)
    path: str = ""
    byteorder: str = "<"

    def value(self, name, default=None):
        """The value ``name``, or ``default`` where the item has none."""
        return self.values.get(name, default)

    def require(self, name):
        """The value ``name``, or a :class:`HistoryFormatError` naming file and item."""
        if name not in self.values:
            raise HistoryFormatError(f"{self.path}: item {self.name!r} has no value {name!r} "
                                     f"(has {sorted(self.values)})")
        return self.values[name]


def is_bi4(path) -> bool:
    """True when ``path`` is a JBinaryData file (reads its first 64 bytes only)."""
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD_SIZE)
    except OSError:
        return False
    return len(head) == _HEAD_SIZE and head.startswith(BI4_MAGIC) and head[58:59] == b"\n"


class _Buffer:
    """A cursor over the bytes of one definition, with the file's byte order."""

    def __init__(self, data, order, path):
        self.data, self.pos, self.order, self.path = data, 0, order, path

    def take(self, fmt):
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.data):
            raise HistoryFormatError(f"{self.path}: a JBinaryData definition ends early "
                                     "(a truncated or damaged file?)")
        (value,) = struct.unpack_from(self.order + fmt, self.data, self.pos)
        self.pos += size
        return value

    def text(self):
        length = self.take("I")
        raw = self.data[self.pos:self.pos + length]
        if len(raw) != length:
            raise HistoryFormatError(f"{self.path}: a string runs past its definition")
        self.pos += length
        return raw.decode("latin-1")

    def value(self, kind):
        """One value of type code ``kind`` (``JBinaryData::OutValue``)."""
        if kind == _TEXT:
            return self.text()
        if kind not in BI4_TYPES:
            raise HistoryFormatError(f"{self.path}: value of unknown type code {kind}")
        scalar, n = BI4_TYPES[kind]
        fmt = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "i8": "q",
               "u8": "Q", "f4": "f", "f8": "d"}[scalar]
        if n == 3:
            return tuple(self.take(fmt) for _ in range(3))
        v = self.take(fmt)
        return bool(v) if kind == _BOOL else v


def _read_exact(f, size, path, what):
    data = f.read(size)
    if len(data) != size:
        raise HistoryFormatError(f"{path}: file ends inside {what} (needs {size} bytes, has "
                                 f"{len(data)}; a truncated file?)")
    return data


def _expect(buf, code):
    found = buf.text()
    if found != code:
        raise HistoryFormatError(f"{buf.path}: expected the JBinaryData code {code!r} at "
                                 f"byte {buf.pos}, found {found[:20]!r} (a damaged file?)")


def _read_array(f, si64, state):
    """One array's definition (``ReadArray``), its data skipped."""
    path, order = state
    size = struct.unpack(order + "I", _read_exact(f, 4, path, "an array definition"))[0]
    buf = _Buffer(_read_exact(f, size, path, "an array definition"), order, path)
    _expect(buf, "\nARRAY")
    name = buf.text()
    buf.take("i")  # hide
    kind = buf.take("i")
    count = buf.take("Q" if si64 else "I")
    nbytes = buf.take("Q" if si64 else "I")
    if kind != _TEXT:
        if kind not in BI4_TYPES:
            raise HistoryFormatError(f"{path}: array {name!r} of unknown type code {kind}")
        scalar, n = BI4_TYPES[kind]
        if nbytes != count * n * np.dtype(scalar).itemsize:
            raise HistoryFormatError(f"{path}: array {name!r}: {nbytes} bytes for {count} "
                                     f"elements of type code {kind}")
    offset = f.tell()
    f.seek(nbytes, os.SEEK_CUR)
    return Bi4Array(name, kind, count, offset, nbytes)


def _read_item(f, si64, state, depth=0):
    """One item and its children (``JBinaryData::ReadItem``), arrays' data skipped."""
    path, order = state
    if depth > 64:
        raise HistoryFormatError(f"{path}: items nested more than 64 deep (a damaged file?)")
    size = struct.unpack(order + "I", _read_exact(f, 4, path, "an item definition"))[0]
    buf = _Buffer(_read_exact(f, size, path, "an item definition"), order, path)
    _expect(buf, "\nITEM\n")
    item = Bi4Item(buf.text(), path=path, byteorder=order)
    buf.take("i"), buf.take("i"), buf.text(), buf.text()  # hide, hidevalues, formats
    n_arrays, n_items, values_size = buf.take("I"), buf.take("I"), buf.take("I")
    if values_size:
        values = _Buffer(_read_exact(f, values_size, path, "the values"), order, path)
        _expect(values, "\nVALUES")
        for _ in range(values.take("I")):
            name = values.text()
            item.values[name] = values.value(values.take("i"))
    for _ in range(n_arrays):
        array = _read_array(f, si64, state)
        item.arrays[array.name] = array
    for _ in range(n_items):
        child = _read_item(f, si64, state, depth + 1)
        item.items[child.name] = child
    return item


def read_bi4_structure(path):
    """The root item of a JBinaryData file, its arrays located but not read.

    Parameters
    ----------
    path : str or path
        A ``.bi4`` / ``.ibi4`` file.

    Returns
    -------
    Bi4Item
        The root item (e.g. ``JPartDataBi4``, with the child item ``PART_0000``).

    Raises
    ------
    HistoryFormatError
        Not a JBinaryData file, a truncated or damaged one (naming the file).
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        head = f.read(_HEAD_SIZE)
        if len(head) < _HEAD_SIZE or not head.startswith(BI4_MAGIC):
            raise HistoryFormatError(f"{path}: not a DualSPHysics JBinaryData (.bi4) file "
                                     f"(expected it to start with {BI4_MAGIC!r})")
        byteorder, si64 = head[60], head[61] != 0
        endian = byteorder - 10 if si64 else byteorder
        if endian not in (0, 1):
            raise HistoryFormatError(f"{path}: byte order code {byteorder} in the head "
                                     "(expected 0 or 1, +10 with 64-bit sizes)")
        return _read_item(f, si64, (path, "<" if endian == 0 else ">"))


def read_bi4_array(item, name):
    """The data of array ``name`` of ``item`` as a numpy array (n,) or (n, 3), native order.

    Text arrays are returned as a list of strings.
    """
    if name not in item.arrays:
        raise HistoryFormatError(f"{item.path}: item {item.name!r} has no array {name!r} "
                                 f"(has {sorted(item.arrays)})")
    array = item.arrays[name]
    if array.type == _TEXT:
        with open(item.path, "rb") as f:
            f.seek(array.offset)
            buf = _Buffer(_read_exact(f, array.nbytes, item.path, f"array {name!r}"),
                          item.byteorder, item.path)
            return [buf.text() for _ in range(array.count)]
    scalar, n = BI4_TYPES[array.type]
    dtype = np.dtype(item.byteorder + scalar)
    data = np.fromfile(item.path, dtype=dtype, count=array.count * n, offset=array.offset)
    if data.size != array.count * n:
        raise HistoryFormatError(f"{item.path}: array {name!r} is cut short ({data.size} of "
                                 f"{array.count * n} numbers; a truncated file?)")
    data = data.astype(dtype.newbyteorder("="), copy=False)
    return data.reshape(-1, 3) if n == 3 else data
