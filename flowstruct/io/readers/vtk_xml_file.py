"""One VTK XML point file (``.vtu``, ``.vtp``) or collection (``.pvd``), parsed with numpy.

The format is VTK's "XML File Formats" (the VTK User's Guide, and ``vtkXMLWriter`` /
``vtkXMLDataParser`` in the VTK sources): a ``<VTKFile type=... byte_order=...
header_type=... compressor=...>`` element whose ``Piece`` holds ``Points``, ``PointData``
and ``FieldData`` arrays, each ``format="ascii"``, ``"binary"`` (base64 inline) or
``"appended"`` (an offset into ``<AppendedData encoding="raw"|"base64">``), optionally in
compressed blocks (``vtkZLibDataCompressor``, ``vtkLZMADataCompressor``). A binary array is
a header of ``header_type`` integers (its byte count, or for compressed data the block
count, block size, last block size and each block's compressed size), then the data.

:func:`read_vtk_xml` returns the points and point arrays of every piece of one file
(cells are not read: particles are points); :func:`read_pvd` returns a collection's
(time, part, file) entries.
"""

from __future__ import annotations

import base64
import os
import re
import xml.etree.ElementTree as ET
import zlib

import numpy as np

from ..errors import HistoryFormatError

__all__ = ["read_pvd", "read_vtk_xml"]

_TYPES = {"Float32": "f4", "Float64": "f8", "Int8": "i1", "UInt8": "u1", "Int16": "i2",
          "UInt16": "u2", "Int32": "i4", "UInt32": "u4", "Int64": "i8", "UInt64": "u8"}
_POINT_TYPES = ("UnstructuredGrid", "PolyData")

try:
    from lzma import LZMAError as _LZMAError
except ImportError:  # a Python without liblzma reads no lzma file, so meets no such error
    _LZMAError = zlib.error


def _decompress(compressor):
    """The decompression function of a ``compressor`` attribute (None: uncompressed)."""
    if compressor in (None, ""):
        return None
    if compressor == "vtkZLibDataCompressor":
        return zlib.decompress
    if compressor == "vtkLZMADataCompressor":
        import lzma

        return lzma.decompress
    raise ValueError(f"compressor {compressor!r} is not supported (zlib and lzma are); "
                     "write the files uncompressed or with zlib")


class _Encoding:
    """How one file stores binary arrays: byte order, header type, compression."""

    def __init__(self, root):
        order = "<" if root.get("byte_order", "LittleEndian") == "LittleEndian" else ">"
        header = _TYPES.get(root.get("header_type", "UInt32"), "u4")
        self.header = np.dtype(order + header)
        self.order = order
        self.decompress = _decompress(root.get("compressor"))

    def data(self, raw_header_and_data, dtype):
        """Values of ``dtype`` from header + data bytes (raw appended, or decoded base64)."""
        hs = self.header.itemsize
        if self.decompress is None:
            nbytes = int(np.frombuffer(raw_header_and_data[:hs], self.header)[0])
            body = raw_header_and_data[hs:hs + nbytes]
        else:
            nblocks = int(np.frombuffer(raw_header_and_data[:hs], self.header)[0])
            sizes = np.frombuffer(raw_header_and_data[3 * hs:(3 + nblocks) * hs], self.header)
            start, parts = (3 + nblocks) * hs, []
            for size in sizes.astype(np.int64):
                parts.append(self.decompress(raw_header_and_data[start:start + size]))
                start += size
            body = b"".join(parts)
        return np.frombuffer(body, dtype=np.dtype(self.order + dtype))

    def header_bytes(self, text):
        """The length in base64 characters of a separately encoded header at ``text``'s
        start, or 0 where header and data were encoded together."""
        hs = self.header.itemsize
        if self.decompress is None:
            n_header = hs
        else:
            first = base64.b64decode(text[:4 * -(-3 * hs // 3)])
            n_header = (3 + int(np.frombuffer(first[:hs], self.header)[0])) * hs
        length = 4 * -(-n_header // 3)
        # Encoded alone, the header ends in base64 padding where its length is not a
        # multiple of 3 (4- and 8-byte headers always are not, with data after them).
        return length if b"=" in text[:length] else 0

    def decode_base64(self, text):
        """Header + data bytes of a base64 array, whether the header was encoded alone."""
        text = b"".join(text.split())
        split = self.header_bytes(text)
        if split:
            return base64.b64decode(text[:split]) + base64.b64decode(text[split:])
        return base64.b64decode(text)


def _split_appended(blob, path):
    """(XML text without the appended block, encoding, appended bytes after the '_')."""
    start = blob.find(b"<AppendedData")
    if start < 0:
        return blob, None, b""
    tag_end = blob.index(b">", start)
    encoding = re.search(rb'encoding\s*=\s*"(\w+)"', blob[start:tag_end])
    underscore = blob.find(b"_", tag_end)
    end = blob.rfind(b"</AppendedData>")
    if underscore < 0 or end < underscore:
        raise HistoryFormatError(f"{path}: AppendedData has no '_' marker or no end "
                                 "(a truncated file?)")
    data = blob[underscore + 1:end]
    return (blob[:start] + b"</VTKFile>",
            encoding.group(1).decode() if encoding else "raw", data)


def _parse(path):
    """(root element, encoding, appended encoding, appended bytes) of one file."""
    with open(path, "rb") as f:
        blob = f.read()
    xml, appended_encoding, appended = _split_appended(blob, path)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as error:
        raise HistoryFormatError(f"{path}: not a readable VTK XML file ({error})") from None
    if root.tag != "VTKFile":
        raise HistoryFormatError(f"{path}: the root element is <{root.tag}>, not <VTKFile>")
    return root, appended_encoding, appended


def _count(element, attribute, default, path):
    """A whole-number attribute (``NumberOfPoints``, ``NumberOfComponents``, ``offset``)."""
    text = element.get(attribute)
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        name = element.get("Name")
        what = f"<{element.tag}>" + (f" {name!r}" if name else "")
        raise HistoryFormatError(f"{path}: {what} has {attribute}={text!r}; expected a "
                                 "whole number >= 0")
    return value


def _ascii(element, dtype, path):
    """The values of an ascii DataArray; a word that is not a number is named."""
    words = (element.text or "").split()
    try:
        return np.array(words, dtype=dtype)
    except (ValueError, OverflowError):
        pass
    for index, word in enumerate(words):
        try:
            np.array(word, dtype=dtype)
        except (ValueError, OverflowError):
            raise HistoryFormatError(
                f"{path}: DataArray {element.get('Name', '?')!r}: value {index} is "
                f"{word!r}; expected a number of type {element.get('type')}") from None
    raise AssertionError("unreachable: every word converts alone")


def _binary(element, encoding, appended, dtype):
    """The values of a ``binary`` (inline base64) or ``appended`` DataArray."""
    appended_encoding, block, offsets = appended
    if element.get("format") == "binary":
        return encoding.data(encoding.decode_base64((element.text or "").encode()), dtype)
    offset = int(element.get("offset", 0))
    chunk = block[offset:]
    if appended_encoding == "base64":  # offsets count base64 characters
        after = [o for o in offsets if o > offset]
        chunk = block[offset:after[0]] if after else chunk
        chunk = encoding.decode_base64(chunk.strip())
    return encoding.data(chunk, dtype)


def _array(element, encoding, appended, path):
    """One DataArray as numpy, shape (n,) or (n, components). ``appended``: the
    AppendedData's encoding, bytes and every array's offset into them, sorted."""
    name = element.get("Name", "?")
    dtype = _TYPES.get(element.get("type"))
    if dtype is None:
        raise HistoryFormatError(f"{path}: DataArray {name!r} has type "
                                 f"{element.get('type')!r}; expected one of {sorted(_TYPES)}")
    fmt = element.get("format", "ascii")
    components = _count(element, "NumberOfComponents", 1, path)
    if fmt == "ascii":
        values = _ascii(element, dtype, path)
    elif fmt in ("binary", "appended"):
        try:
            values = _binary(element, encoding, appended, dtype)
        except (ValueError, zlib.error, _LZMAError) as error:  # bad base64, short, corrupt
            raise HistoryFormatError(f"{path}: DataArray {name!r} ({fmt}) cannot be decoded "
                                     f"({error}); a truncated or damaged file?") from None
    else:
        raise HistoryFormatError(f"{path}: DataArray {name!r} has format {fmt!r}")
    if components > 1:
        if values.size % components:
            raise HistoryFormatError(f"{path}: DataArray {name!r}: {values.size} values are "
                                     f"not a whole number of {components}-vectors")
        values = values.reshape(-1, components)
    return values


def _piece_points(piece, array, path):
    """A Piece's points as (n, 3) float64 (2D points padded with z = 0), checked against
    its ``NumberOfPoints``; None for a Piece of no points and no ``<Points>``."""
    n = _count(piece, "NumberOfPoints", 0, path)
    element = piece.find("Points/DataArray")
    if element is None:
        if n:
            raise HistoryFormatError(f"{path}: a Piece with {n} points has no <Points>")
        return None
    if element.get("Name") is None:  # so that a refusal names the array
        element.set("Name", "Points")
    values = np.asarray(array(element), dtype=np.float64)
    if values.ndim == 1:  # NumberOfComponents not given: n rows of whatever there is
        whole = n and values.size and values.size % n == 0
        values = values.reshape(n, -1) if whole else values.reshape(-1, 1 if values.size else 3)
    if values.shape[0] != n or not 1 <= values.shape[1] <= 3:
        raise HistoryFormatError(
            f"{path}: a Piece with NumberOfPoints={n} has {values.size} values in <Points>; "
            f"expected {n} points of 3 components, or 2 (x, y): {3 * n} or {2 * n} values")
    return np.pad(values, ((0, 0), (0, 3 - values.shape[1])))


def read_vtk_xml(path):
    """The points and point data of a VTK XML UnstructuredGrid or PolyData file.

    Parameters
    ----------
    path : str
        A ``.vtu`` or ``.vtp`` file.

    Returns
    -------
    points : ndarray, shape (n, 3), float64
        Every piece's points, one after the other.
    point_data : dict of str to ndarray, shape (n,) or (n, components)
        The point arrays by name (those every piece has).
    field_data : dict of str to ndarray
        The dataset's field arrays (e.g. ``TimeValue``), numeric ones only.
    """
    path = os.fspath(path)
    root, appended_encoding, appended = _parse(path)
    kind = root.get("type")
    if kind not in _POINT_TYPES:
        raise HistoryFormatError(f"{path}: a VTK XML {kind!r} file; particles are read from "
                                 f"{' or '.join(_POINT_TYPES)} files (.vtu, .vtp)")
    encoding = _Encoding(root)
    grid = root.find(kind)
    if grid is None:
        raise HistoryFormatError(f"{path}: <VTKFile type={kind!r}> has no <{kind}> element; "
                                 f"expected one holding the file's Piece elements")
    offsets = sorted({_count(e, "offset", 0, path) for e in root.iter("DataArray")
                      if e.get("format") == "appended"})

    def array(element):
        return _array(element, encoding, (appended_encoding, appended, offsets), path)

    field_data = {}
    for element in grid.findall("FieldData/DataArray"):
        if element.get("type") in _TYPES:
            field_data[element.get("Name", "?")] = array(element)
    points, pieces = [], []
    for piece in grid.findall("Piece"):
        xyz = _piece_points(piece, array, path)
        if xyz is None:
            continue
        points.append(xyz)
        pieces.append({e.get("Name", "?"): array(e) for e in piece.findall("PointData/DataArray")})
    if not points:
        raise HistoryFormatError(f"{path}: no Piece with points")
    common = set.intersection(*[set(p) for p in pieces])
    point_data = {name: np.concatenate([p[name] for p in pieces]) for name in pieces[0]
                  if name in common}
    return np.concatenate(points), point_data, field_data


def read_pvd(path):
    """The entries of a ParaView collection (``.pvd``): [(time, part, file path)].

    File paths are made relative to the ``.pvd``'s folder, as ParaView reads them.
    """
    path = os.fspath(path)
    root, _, _ = _parse(path)
    if root.get("type") != "Collection":
        raise HistoryFormatError(f"{path}: a VTK XML {root.get('type')!r} file, not a "
                                 "Collection (.pvd)")
    folder = os.path.dirname(os.path.abspath(path))
    entries = []
    for element in root.iter("DataSet"):
        name = element.get("file")
        if not name:
            raise HistoryFormatError(f"{path}: a DataSet without a file attribute")
        try:
            time = float(element.get("timestep", "nan"))
        except ValueError:
            raise HistoryFormatError(f"{path}: DataSet {name!r} has timestep "
                                     f"{element.get('timestep')!r}, not a number") from None
        entries.append((time, element.get("part", "0"), os.path.join(folder, name)))
    if not entries:
        raise HistoryFormatError(f"{path}: the collection lists no DataSet")
    return entries
