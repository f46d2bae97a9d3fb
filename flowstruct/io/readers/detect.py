"""Which code wrote a particle output, told from the files' contents; one entry point.

:func:`detect` looks at a file, a folder, a glob or a list of files and says which reader
takes it, from the bytes (never from the names alone):

========================  ==============================================================
format                    recognised by
========================  ==============================================================
``history``               netCDF classic signature ``CDF\\x01/2/5``, or the HDF5
                          signature with the global attribute ``featureType`` (our
                          histories, ``data_schema.md``)
``pysph``                 HDF5 with the groups ``particles`` and ``solver_data``, or a
                          zip (``.npz``) holding ``particles.npy`` and ``solver_data.npy``
``dualsphysics``          the ``.bi4`` title (:func:`flowstruct.io.readers.bi4.is_bi4`),
                          PartVTK's legacy ``# vtk DataFile`` header, or its CSV header
                          line ``Pos.x [m];...``; a folder with ``data/Part_*.bi4``
``vtk_xml``               ``<VTKFile`` (``.vtu``/``.vtp`` point files, ``.pvd``)
========================  ==============================================================

:func:`open_any` opens what :func:`detect` found with its reader
(:func:`flowstruct.open_history`, :func:`~flowstruct.io.readers.open_pysph`,
:func:`~flowstruct.io.readers.open_dualsphysics`, :func:`~flowstruct.io.readers.open_vtk_xml`),
``format=`` forcing one; :func:`describe` is the one line the commands print about it.
:func:`reader_options` sets the reader keywords (and format) that
:func:`flowstruct.open_history` uses when it is called without them (the commands' own
``--reader-option KEY=VALUE``).
"""

from __future__ import annotations

import contextlib
import contextvars
import glob
import inspect
import os
import zipfile
from dataclasses import dataclass

from ..errors import HistoryFormatError

__all__ = ["FORMATS", "Detected", "describe", "detect", "open_any", "reader_options",
           "sniff"]

#: Format name -> what it is, for messages.
FORMATS = {
    "history": "flowstruct solver history (CF netCDF)",
    "pysph": "PySPH output (.hdf5 / .npz)",
    "dualsphysics": "DualSPHysics output (.bi4, PartVTK .vtk / .csv)",
    "vtk_xml": "VTK XML series (.vtu / .vtp / .pvd)",
}
#: What each format's check looks for, for the message about a file none of them takes.
_LOOKED_FOR = {
    "history": "a netCDF/HDF5 signature with the attribute featureType",
    "pysph": "HDF5 groups 'particles' and 'solver_data', or an .npz with those members",
    "dualsphysics": "a .bi4 title (#FileJBD), a '# vtk DataFile' or a 'Pos.x' CSV header",
    "vtk_xml": "a '<VTKFile' element",
}
_HDF5 = b"\x89HDF\r\n\x1a\n"
_NETCDF_CLASSIC = (b"CDF\x01", b"CDF\x02", b"CDF\x05")
#: Files beside the output that no reader takes (run logs, case files, figures).
_SIDE_FILES = (".info", ".log", ".xml", ".out", ".txt", ".json", ".md", ".png", ".jpg",
               ".ibi4", ".lock", ".xdmf", ".py", ".toml", ".pdf")

_OPTIONS = contextvars.ContextVar("flowstruct_reader_options", default=None)


@dataclass(frozen=True)
class Detected:
    """What :func:`detect` found: the ``format`` (a key of :data:`FORMATS`), what its
    reader is given (``source``: a path or a list of paths) and a note for the user."""

    format: str
    source: object
    note: str = ""


def _regular(path):
    """``path``'s status, refusing what is not a regular file (a FIFO would block): the one
    definition, :func:`solver.core.limits.regular_file` (a HistoryFormatError naming what
    the path is)."""
    from solver.core.limits import regular_file

    return regular_file(path, "particle-output", error=HistoryFormatError)


def _hdf5_format(path):
    """"pysph", "history" or None for an HDF5 file, from its groups and attributes."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if "particles" in f and "solver_data" in f:
                return "pysph", ""
            if "featureType" in f.attrs or "trajectory" in f:
                return "history", ""
            return None, f"is HDF5 with groups {sorted(f.keys())[:8]} and no featureType"
    except OSError:
        # Locked by a writer, truncated, damaged: the history reader says which.
        return "history", ""


def _head(path, size=4096):
    with open(path, "rb") as f:
        return f.read(size)


def _is_bi4(path, head):
    try:
        from .bi4 import is_bi4
    except ImportError:  # the reader's module not there: its title by hand
        return b"#FileJBD" in head[:16]
    return is_bi4(path)


def sniff(path):
    """The format of one file from its first bytes: (format or None, why not).

    Parameters
    ----------
    path : str

    Returns
    -------
    (str or None, str)
        A key of :data:`FORMATS`, or None and what the file looked like.
    """
    _regular(path)
    head = _head(path)
    if head.startswith(_HDF5):
        return _hdf5_format(path)
    if head.startswith(_NETCDF_CLASSIC):
        return "history", ""
    if head.startswith(b"PK\x03\x04"):
        try:
            names = set(zipfile.ZipFile(path).namelist())
        except (zipfile.BadZipFile, OSError) as error:
            return None, f"is a damaged zip ({error})"
        if {"particles.npy", "solver_data.npy"} <= names:
            return "pysph", ""
        return None, f"is a zip (.npz) with members {sorted(names)[:6]}"
    if _is_bi4(path, head):
        return "dualsphysics", ""
    if head.lstrip().startswith(b"# vtk DataFile"):
        return "dualsphysics", ""
    if b"<VTKFile" in head[:1024]:
        return "vtk_xml", ""
    text = head.decode("latin-1")
    if any(line.lstrip().startswith("Pos.x") for line in text.splitlines()[:5]):
        return "dualsphysics", ""
    if path.lower().endswith(".nc"):
        return "history", ""  # named as a history: its reader says what is wrong
    return None, f"starts with {head[:16]!r}"


def _unknown(path, why):
    tried = "; ".join(f"{FORMATS[name]} needs {looked}" for name, looked in _LOOKED_FOR.items())
    return HistoryFormatError(f"{path}: no known particle-output format (the file {why}); "
                              f"tried: {tried}; none found")


def _files_of(spec):
    """The files of a path, glob or list (a folder is handled by the caller)."""
    if isinstance(spec, (str, os.PathLike)):
        spec = os.fspath(spec)
        if any(ch in spec for ch in "*?["):
            found = sorted(glob.glob(spec))
            if not found:
                raise FileNotFoundError(f"{spec}: no file matches this pattern")
            return found
        return [spec]
    files = []
    for item in spec:
        files.extend(_files_of(item))
    if not files:
        raise FileNotFoundError("no input files given")
    return files


def _by_content(files, strict=True):
    """{format: [files]} of files, one file sniffed per extension (a run's files of one
    extension are of one format). A file no format takes is refused, naming it; not
    ``strict`` (a folder's files), only where no other file is of a known format."""
    groups, formats, unknown = {}, {}, None
    for path in files:
        groups.setdefault(os.path.splitext(path)[1].lower(), []).append(path)
    for ext, paths in sorted(groups.items()):
        found, why = sniff(paths[0])
        if found is None:
            unknown = unknown or _unknown(paths[0], why)
            continue
        formats.setdefault(found, []).extend(paths)
    if unknown is not None and (strict or not formats):
        raise unknown
    return formats


def _folder_files(folder):
    """A folder's files that may be particle output (no side files, no hidden files)."""
    files = sorted(p for p in glob.glob(os.path.join(folder, "*")) if os.path.isfile(p)
                   and os.path.splitext(p)[1].lower() not in _SIDE_FILES
                   and not os.path.basename(p).startswith("."))
    if not files:
        raise FileNotFoundError(f"{folder}: no particle-output files in this folder")
    return files


def _folder(folder):
    """What a folder holds: a DualSPHysics run (``data/`` with .bi4), else its files."""
    for candidate in (folder, os.path.join(folder, "data")):
        bi4 = sorted(glob.glob(os.path.join(candidate, "Part_*.bi4")))
        if bi4 and _is_bi4(bi4[0], _head(bi4[0])):
            return Detected("dualsphysics", folder, f"DualSPHysics .bi4 parts in {candidate}")
    formats = _by_content(_folder_files(folder), strict=False)
    if len(formats) > 1:
        raise HistoryFormatError(
            f"{folder}: files of several formats: " + "; ".join(
                f"{FORMATS[k]}: {os.path.basename(v[0])}..." for k, v in formats.items())
            + "; give the files of one (a glob such as DIR/*.hdf5)")
    (fmt, paths), = formats.items()
    if fmt == "vtk_xml":
        return Detected(fmt, folder)  # its .pvd if it has one (open_vtk_xml)
    if fmt == "history" and len(paths) > 1:
        raise HistoryFormatError(f"{folder}: {len(paths)} histories "
                                 f"({', '.join(os.path.basename(p) for p in paths[:3])}...); "
                                 "give one file")
    return Detected(fmt, paths[0] if fmt == "history" else paths)


def detect(spec, format=None):
    """Which reader takes ``spec``: a file, a folder, a glob or a list of files.

    Parameters
    ----------
    spec : str, path or list of them
    format : str, optional
        A key of :data:`FORMATS`: take this reader without looking (the files are still
        listed).

    Returns
    -------
    Detected

    Raises
    ------
    FileNotFoundError
        Nothing there.
    HistoryFormatError
        A file no format takes (the message names every format tried and what it looked
        for), or files of several formats.
    """
    if format is not None and format not in FORMATS:
        raise ValueError(f"format={format!r}: expected one of {', '.join(FORMATS)}")
    if isinstance(spec, (str, os.PathLike)) and os.path.isdir(spec):
        if format is None:
            return _folder(os.fspath(spec))
        return Detected(format, os.fspath(spec) if format in ("vtk_xml", "dualsphysics")
                        else _folder_files(os.fspath(spec)))
    files = _files_of(spec)
    for path in files:
        _regular(path)
    if format is not None:
        return Detected(format, files[0] if len(files) == 1 else files)
    formats = _by_content(files)
    if len(formats) > 1:
        raise HistoryFormatError(f"{files[0]}: the files given are of several formats "
                                 f"({', '.join(FORMATS[k] for k in formats)}); give one run")
    (fmt, paths), = formats.items()
    if fmt == "history" and len(paths) > 1:
        raise HistoryFormatError(f"{paths[0]}: {len(paths)} histories given; give one")
    if fmt == "pysph" and len(paths) == 1:
        return _pysph_run_of(paths[0])
    return Detected(fmt, paths[0] if len(paths) == 1 else paths)


def _pysph_run_of(path):
    """One PySPH output file stands for its run: every ``<stem>_NNNNN.<ext>`` beside it
    (PySPH's reader checks the set against the run's log)."""
    import re

    match = re.match(r"^(?P<stem>.*)_\d+\.(?P<ext>hdf5|npz)$", os.path.basename(path))
    if match is None:
        return Detected("pysph", [path])
    pattern = os.path.join(glob.escape(os.path.dirname(path)),
                           f"{glob.escape(match['stem'])}_[0-9]*.{match['ext']}")
    run = sorted(glob.glob(pattern))
    note = f"the run of {os.path.basename(path)}: {len(run)} output files" if len(run) > 1 else ""
    return Detected("pysph", run, note)


# -- opening --------------------------------------------------------------------------------


def _reader(fmt):
    from . import open_dualsphysics, open_pysph
    from .vtk_xml import open_vtk_xml

    return {"pysph": open_pysph, "dualsphysics": open_dualsphysics,
            "vtk_xml": open_vtk_xml}[fmt]


def _checked_options(reader, options, source):
    """``options`` restricted to what ``reader`` takes; an unknown one is an error."""
    accepted = [name for name, p in inspect.signature(reader).parameters.items()
                if p.kind is p.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ValueError(f"{source}: reader option(s) {unknown} are not options of "
                         f"{reader.__name__} (which takes {', '.join(accepted)})")
    return options


def open_any(spec, *, format=None, chunks=None, context_options=None, **options):
    """Open any particle output as the Dataset of :func:`flowstruct.open_history`.

    Parameters
    ----------
    spec : str, path or list of them
        A file, folder, glob or list of files (:func:`detect`).
    format : str, optional
        Force a reader (a key of :data:`FORMATS`).
    chunks : dict, optional
        As :func:`flowstruct.open_history`: None loads everything into memory; other
        codes' readers are lazy with one chunk per frame, rechunked to ``chunks``.
    context_options : dict, optional
        Reader keywords from :func:`reader_options`: used where ``options`` are not
        given, and not for our own histories.
    **options
        Keywords of the reader (e.g. ``kernel``, ``smoothing_length``, ``spacing``,
        ``time_out``); an option the reader does not take is an error.

    Returns
    -------
    xarray.Dataset
        With ``ds.attrs["input_format"]`` the format (a key of :data:`FORMATS`).
    """
    found = detect(spec, format)
    if found.format == "history":
        if options:
            raise ValueError(f"{found.source}: a flowstruct history takes no reader options "
                             f"(got {sorted(options)})")
        from ..netcdf import open_netcdf_history

        ds = open_netcdf_history(found.source, chunks)
    else:
        reader = _reader(found.format)
        options = options or dict(context_options or {})
        ds = reader(found.source, **_checked_options(reader, options, found.source))
        ds = ds.load() if chunks is None else _rechunked(ds, chunks)
        # As xarray's: the input, which writers refuse to go over; the folder or glob given.
        origin = spec if isinstance(spec, (str, os.PathLike)) else found.source[0]
        ds.encoding["source"] = os.path.abspath(origin)
        from ..checks import check_dataset

        check_dataset(ds, os.fspath(origin))  # open_history's value checks (flowstruct.io.checks)
    ds.attrs.setdefault("input_format", found.format)
    announce = (_OPTIONS.get() or {}).get("announce")
    if announce is not None:
        announce(describe(ds) + (f" ({found.note})" if found.note else ""))
    return ds


def _rechunked(ds, chunks):
    if isinstance(chunks, dict) and chunks:
        return ds.chunk({dim: size for dim, size in chunks.items() if dim in ds.dims})
    return ds


@contextlib.contextmanager
def reader_options(format=None, announce=None, **options):
    """Within the block, :func:`flowstruct.open_history` called without a format or reader
    options uses these (the commands' ``--format`` and ``--reader-option``; ignored for
    our own histories, which need none), and ``announce(line)`` is called with
    :func:`describe`'s line of every input opened."""
    token = _OPTIONS.set({"format": format, "announce": announce, "options": options})
    try:
        yield
    finally:
        _OPTIONS.reset(token)


def current_options():
    """The innermost :func:`reader_options`: {"format": ..., "options": {...}} (empty
    when there is none)."""
    context = _OPTIONS.get() or {}
    return {"format": context.get("format"), "options": dict(context.get("options", {}))}


# -- the line the commands print ------------------------------------------------------------

_CODE_NAMES = {"history": "flowstruct solver history", "pysph": "PySPH run",
               "dualsphysics": "DualSPHysics run", "vtk_xml": "VTK XML series"}


def code_version(attrs):
    """The version of the code that wrote another code's output, where it says (e.g.
    DualSPHysics' "v5.2.269" in the .bi4 reader's ``source``), else ""."""
    import re

    if attrs.get("code_version"):
        return str(attrs["code_version"])
    found = re.search(r"\bv(\d+(?:\.\d+)+)", str(attrs.get("source", "")))
    return found.group(1) if found else ""


def describe(ds):
    """One line about an opened output, e.g. "DualSPHysics 5.2 run, 2 frames, 15,844
    particles (5,700 fluid), dp 0.05 m, h 0.104 m, 3D"."""
    import numpy as np

    attrs = ds.attrs
    fmt = attrs.get("input_format", "history")
    name = _CODE_NAMES.get(fmt, fmt)
    version = code_version(attrs)
    if fmt != "history" and version:
        name = name.replace(" run", f" {'.'.join(version.split('.')[:2])} run")
    if fmt == "history" and "source_format" in attrs:
        name = f"flowstruct history converted from {attrs.get('code', attrs['source_format'])}"
    n_fluid = int((np.asarray(ds["kind"].values) == 0).sum())
    parts = [name, f"{ds.sizes['time']:,} frame{'s' if ds.sizes['time'] != 1 else ''}",
             f"{ds.sizes['particle']:,} particles ({n_fluid:,} fluid)"]
    if "spacing" in attrs:
        parts.append(f"dp {float(attrs['spacing']):.3g} m")
    parts.append(f"h {float(attrs['smoothing_length']):.3g} m")
    parts.append(f"{int(attrs['dimension'])}D")
    return ", ".join(parts)
