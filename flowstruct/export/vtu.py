"""VTK XML writers: a point file (``.vtu``, vertex cells) and a ParaView collection (``.pvd``).

:func:`write_vtu` writes a VTK XML UnstructuredGrid whose arrays are appended binary
(``<AppendedData encoding="raw">``), little-endian, ``header_type="UInt64"``, compressed
by default with zlib (``compressor="vtkZLibDataCompressor"``: each array cut in blocks of
:data:`BLOCK_SIZE` bytes, each block deflated, a header of the block count, the block
size, the last block's size and every compressed size, as VTK's own writer does). Arrays
keep their dtype (float32 positions stay float32). :func:`write_pvd` writes the
collection ParaView opens as one time series, of one or several parts per time.

numpy, zlib and the standard library only. flowstruct's own reader
(:func:`flowstruct.io.readers.vtk_xml_file.read_vtk_xml`, behind ``flowstruct.open_vtk_xml``)
and meshio read these files back (``tests/flowstruct_tests/export/test_vtu.py``; the
export-vtk command's frames in ``test_vtk.py`` and ``test_vtk_lean.py``); a file of zero
points (a frame every particle has left) reads back as empty arrays with flowstruct's
reader (meshio 5.3 reads no file of zero cells). See ``docs/guide/paraview.md``.
"""

from __future__ import annotations

import zlib
from xml.sax.saxutils import quoteattr

import numpy as np

#: Uncompressed bytes per zlib block (VTK's writer uses 32 KiB; larger blocks compress a
#: little better and every VTK reader takes any size from the header).
BLOCK_SIZE = 1 << 20
#: zlib level: the float bits of positions and fields barely compress further at higher
#: levels (docs/performance.md, *ParaView export*), so the fastest.
ZLIB_LEVEL = 1

_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
              np.dtype(np.int8): "Int8", np.dtype(np.uint8): "UInt8"}


def vector3(values):
    """(n, d) -> (n, 3): ParaView's vectors have three components (2D: z = 0)."""
    values = np.asarray(values)
    if values.ndim == 2 and values.shape[1] < 3:
        values = np.concatenate([values, np.zeros((values.shape[0], 3 - values.shape[1]),
                                                  dtype=values.dtype)], axis=1)
    return values


def encode_block(raw, compress):
    """One appended array: UInt64 header + bytes; zlib-compressed blocks if ``compress``."""
    if not compress:
        return np.uint64(len(raw)).tobytes() + raw
    view = memoryview(raw)
    pieces = [zlib.compress(view[i:i + BLOCK_SIZE], ZLIB_LEVEL)
              for i in range(0, len(raw), BLOCK_SIZE)]
    last = len(raw) - (len(pieces) - 1) * BLOCK_SIZE if pieces else 0
    header = np.array([len(pieces), BLOCK_SIZE, last, *map(len, pieces)], dtype="<u8")
    return header.tobytes() + b"".join(pieces)


def _as_written(values):
    """The array as the file holds it: bool as UInt8, unknown types as Float64, LE."""
    values = np.asarray(values)
    if values.dtype == bool:
        values = values.astype(np.uint8)
    if values.dtype not in _VTK_TYPES:
        values = values.astype(np.float64)
    return np.ascontiguousarray(values).astype(values.dtype.newbyteorder("<"), copy=False)


class _Appended:
    """The DataArray headers and the appended bytes of one file, in order."""

    def __init__(self, compress):
        self.compress, self.blocks, self.offset = compress, [], 0

    def add(self, values, name):
        values = _as_written(values)
        block = encode_block(values.tobytes(), self.compress)
        components = 1 if values.ndim == 1 else values.shape[1]
        header = (f'<DataArray type="{_VTK_TYPES[np.dtype(values.dtype.name)]}" '
                  f'Name={quoteattr(name)} NumberOfComponents="{components}" '
                  f'format="appended" offset="{self.offset}"/>')
        self.blocks.append(block)
        self.offset += len(block)
        return header


def _points_dtype(points):
    points = np.asarray(points)
    return points.dtype if points.dtype in (np.float32, np.float64) else np.float64


def write_vtu(path, points, point_data, *, overwrite=True, compress=True):
    """Write one VTK XML UnstructuredGrid of vertex cells with appended binary data.

    Parameters
    ----------
    path : path
        Written atomically (:func:`flowstruct.io.checks.atomic_file`).
    points : ndarray (n, 2 or 3)
        float32 stays float32 (a float32 history's precision); others are float64.
    point_data : dict name -> ndarray (n,) or (n, components); float64/float32/int64/
        int32/int8/uint8 (bool is written as UInt8), each kept in its dtype.
    overwrite : bool
        Replace an existing ``path`` (else OutputExistsError).
    compress : bool
        zlib blocks (``vtkZLibDataCompressor``), default; False: raw bytes.
    """
    points = np.ascontiguousarray(vector3(np.asarray(points, dtype=_points_dtype(points))))
    n = points.shape[0]
    appended = _Appended(compress)
    point_headers = []
    for name, values in point_data.items():
        values = np.asarray(values)
        if values.shape[0] != n:
            raise ValueError(f"point data {name!r} has {values.shape[0]} rows, points {n}")
        point_headers.append(appended.add(vector3(values) if values.ndim == 2 else values,
                                          name))
    points_header = appended.add(points, "Points")
    index = np.int32 if n < 2**31 - 1 else np.int64  # VTK reads either; Int32 is half
    cell_headers = [appended.add(np.arange(n, dtype=index), "connectivity"),
                    appended.add(np.arange(1, n + 1, dtype=index), "offsets"),
                    appended.add(np.ones(n, dtype=np.uint8), "types")]  # VTK_VERTEX
    compressor = ' compressor="vtkZLibDataCompressor"' if compress else ""
    xml = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        f'header_type="UInt64"{compressor}>\n'
        '  <UnstructuredGrid>\n'
        f'    <Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n'
        '      <PointData>\n' + "".join(f"        {h}\n" for h in point_headers)
        + '      </PointData>\n'
        f'      <Points>\n        {points_header}\n      </Points>\n'
        '      <Cells>\n' + "".join(f"        {h}\n" for h in cell_headers)
        + '      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n'
        '  <AppendedData encoding="raw">\n   _')
    from ..io.checks import atomic_file

    with atomic_file(path, overwrite=overwrite) as out:
        out.write(xml.encode())
        out.writelines(appended.blocks)
        out.write(b"\n  </AppendedData>\n</VTKFile>\n")


def write_pvd(path, entries, *, overwrite=True):
    """Write a ParaView collection, atomically (replacing ``path`` only with ``overwrite``).

    ``entries``: (time, file name relative to the .pvd) or (time, file name, part, name)
    tuples. Several parts at one time are the blocks of that time's multiblock dataset in
    ParaView (e.g. part 0 the moving particles, part 1 the walls' file, listed at every
    time so that it shows at every time although it is written once).
    """
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             '  <Collection>']
    for entry in entries:
        time, name = entry[0], entry[1]
        part, block = (entry[2], entry[3]) if len(entry) > 2 else (0, None)
        label = f" name={quoteattr(block)}" if block else ""
        lines.append(f'    <DataSet timestep="{float(time)!r}" group="" part="{part}"'
                     f'{label} file={quoteattr(name)}/>')
    lines += ['  </Collection>', '</VTKFile>', '']
    from ..io.checks import atomic_file

    with atomic_file(path, "w", overwrite=overwrite) as out:
        out.write("\n".join(lines))
