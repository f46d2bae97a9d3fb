"""DualSPHysics' own output (``data/Part_XXXX.bi4``, ``Part_Head.ibi4``) as a Dataset.

:func:`open_dualsphysics_bi4` returns the Dataset of :func:`flowstruct.open_history`
(``data_schema.md``, "Other codes' output"), laid out as
:func:`flowstruct.io.readers.open_dualsphysics` lays out PartVTK files, but with nothing typed
by hand: the spacing ``Dp``, the smoothing length ``H``, ``RhopZero``, ``B``, ``Gamma``,
the particle counts (fixed, moving, floating, fluid) and the masses ``MassBound`` /
``MassFluid`` are the files' own values, and each part's time is its ``TimeStep``. The
kernel, which the ``.bi4`` files do not record, is read from the run's ``Run.out``
(``Kernel="Wendland"``) or case XML (``<parameter key="Kernel" value="2"/>``) beside them.

What the files hold, from the DualSPHysics sources (<https://github.com/DualSPHysics/
DualSPHysics>, LGPL 2.1): ``src/source/JPartDataBi4.cpp`` (``ConfigParticles``,
``ConfigCtes``, ``AddPartInfo``, ``AddPartData``: a root item ``JPartDataBi4`` with the
constants, a child ``PART_%04u`` with ``TimeStep``, ``Npok`` and the arrays ``Idp``
(uint) or ``Idpd``, ``Pos`` (float3) or ``Posd`` (double3, ``SavePosDouble``), ``Vel``,
``Rhop`` and any extra array such as ``Press`` or ``GradPres``; ``GetFileNamePart``: the
names ``Part_%04u.bi4``, ``Part_p%02d_%04u.bi4`` for pieces), ``JPartDataHead.cpp``
(``SaveFile``: ``Part_Head.ibi4``), ``JPartDataHead::ConfigParticles`` (the Mk blocks are
in type order, so ``Idp`` below ``CaseNfixed + CaseNmoving + CaseNfloat`` is boundary) and
``JSph::LoadKernelSelection`` (``Kernel`` 1 cubic spline, 2 Wendland, 2 by default).

Lazily: at opening every file's item structure is read (its values and where its arrays
lie: a few hundred bytes per file) plus the first part's ``Idp``; each part is then one
:func:`dask.delayed` task that opens its own file(s), so a ``dask.distributed`` worker
needs nothing but the path.
"""

from __future__ import annotations

import glob
import math
import os
import re
import warnings

import dask
import numpy as np

from solver.core import schema

from ..dataset import assemble
from ..errors import HistoryFormatError
from ._common import check_dimension, expand_paths, lazy_frames, report_incomplete
from ._bi4_scatter import mark_rows, scatter_rows, scatter_tait
from .bi4 import read_bi4_array, read_bi4_structure

__all__ = ["check_given_constants", "find_bi4_parts", "open_dualsphysics_bi4"]

_PART_NAME = re.compile(r"^Part(?:_p(?P<piece>\d+))?_(?P<part>\d+)\.bi4$")
_HEAD_NAME = "Part_Head.ibi4"
#: DualSPHysics' kernel codes (JSph::LoadKernelSelection) and Run.out names
#: (FunSphKernelsCfg.cpp), to flowstruct's kernels.
_KERNEL_CODES = {1: "cubic_spline", 2: "wendland_c2"}
_KERNEL_NAMES = {"cubic": "cubic_spline", "wendland": "wendland_c2"}


def find_bi4_parts(path):
    """The ``.bi4`` part files of a run: from a ``data/`` folder, the ``<case>_out``
    folder above it, a glob or a list; [] where ``path`` holds none."""
    if isinstance(path, (str, os.PathLike)) and os.path.isdir(path):
        for folder in (os.fspath(path), os.path.join(os.fspath(path), "data")):
            found = sorted(glob.glob(os.path.join(glob.escape(folder), "Part*_*.bi4")))
            found = [p for p in found if _PART_NAME.match(os.path.basename(p))]
            if found:
                return found
        return []
    try:
        paths = expand_paths(path, "DualSPHysics .bi4")
    except (FileNotFoundError, ValueError):
        return []
    parts = [p for p in paths if _PART_NAME.match(os.path.basename(p))]
    # DualSPHysics' other files in data/ (Part_Head.ibi4, PartInfo.ibi4, PartOut_000.obi4)
    # may come with a glob such as "data/*": they are not parts.
    if parts and all(p in parts or p.lower().endswith((".ibi4", ".obi4")) for p in paths):
        return parts
    return []


def _group_parts(paths):
    """{part: [piece paths]} from the file names, checked against the pieces' count."""
    parts = {}
    for path in paths:
        match = _PART_NAME.match(os.path.basename(path))
        if not match:
            raise HistoryFormatError(f"{path}: not named like DualSPHysics output "
                                     "(Part_<part>.bi4 or Part_p<piece>_<part>.bi4)")
        parts.setdefault(int(match["part"]), []).append(path)
    return {part: sorted(files) for part, files in sorted(parts.items())}


def _scan_parts(parts):
    """Per part (structure of each piece, problems): unreadable files become problems."""
    scanned, problems = {}, []
    for part, files in parts.items():
        try:
            items = [_part_item(read_bi4_structure(p), p, part) for p in files]
        except (HistoryFormatError, OSError) as error:
            problems.append(str(error))
            continue
        npiece = items[0][0].value("Npiece", 1)
        if len(files) != npiece:
            problems.append(f"{files[0]}: part {part} has {len(files)} of its {npiece} pieces")
            continue
        scanned[part] = items
    numbers = sorted(parts)
    gaps = [p for p in range(numbers[0], numbers[-1] + 1) if p not in parts]
    if gaps:
        problems.append(f"{os.path.dirname(parts[numbers[0]][0]) or '.'}: part(s) {gaps} "
                        f"missing (have {numbers[0]}-{numbers[-1]})")
    return scanned, problems


def _part_item(root, path, part):
    """(root item, PART item) of one file, with its arrays checked to lie in the file."""
    item = root.items.get(f"PART_{part:04d}")
    if item is None:
        raise HistoryFormatError(f"{path}: no item PART_{part:04d} (has {sorted(root.items)})")
    size = os.path.getsize(path)
    for array in item.arrays.values():
        if array.offset + array.nbytes > size:
            raise HistoryFormatError(f"{path}: array {array.name!r} runs past the end of the "
                                     f"file ({size} bytes; a truncated file?)")
    return root, item


def _constants(directory, first_root):
    """The case's constants: Part_Head.ibi4 where it is there, else the first part's."""
    head_path = os.path.join(directory, _HEAD_NAME)
    source = read_bi4_structure(head_path) if os.path.exists(head_path) else first_root
    values = dict(source.values)
    values.setdefault("RhopZero", values.get("Rhop0"))
    needed = ["Dp", "H", "B", "Gamma", "RhopZero", "MassBound", "MassFluid", "CaseNp",
              "CaseNfixed", "CaseNmoving", "CaseNfloat", "CaseNfluid"]
    missing = [k for k in needed if values.get(k) is None]
    if missing:
        raise HistoryFormatError(f"{source.path}: no value(s) {missing} (a DualSPHysics "
                                 "Part_Head.ibi4 or Part_XXXX.bi4 has them)")
    values["source"] = source.path
    return values


# -- the kernel -------------------------------------------------------------------------


def _run_folders(directory):
    """The data folder and the two above it (``<case>_out/data`` -> ``<case>_out``, case)."""
    folders = [os.path.abspath(directory)]
    for _ in range(2):
        folders.append(os.path.dirname(folders[-1]))
    return list(dict.fromkeys(folders))


def _kernel_from_run_out(path):
    """The kernel DualSPHysics logged in Run.out (``Kernel="Wendland"``), or None."""
    with open(path, errors="replace") as f:
        found = re.findall(r'^Kernel="?([A-Za-z]+)', f.read(), flags=re.MULTILINE)
    for name in reversed(found):
        for word, kernel in _KERNEL_NAMES.items():
            if name.lower().startswith(word):
                return kernel
    return None


_XML_TAG = re.compile(r'<(?P<tag>[\w.:-]+)(?P<attrs>(?:\s+[\w#.:-]+\s*=\s*"[^"]*")*)\s*/?>')
_XML_ATTR = re.compile(r'([\w#.:-]+)\s*=\s*"([^"]*)"')


def _kernel_from_xml(path):
    """The kernel of a case XML's ``execution/parameters`` (``Kernel`` 1 or 2; 2 when the
    parameters omit it, as DualSPHysics does), or None where it has no such section.

    Read by pattern, not by an XML parser: GenCase's files may put a comment before the
    declaration, and a comment attribute may hold a bare ``<``, which DualSPHysics'
    parser accepts and ElementTree refuses.
    """
    with open(path, "rb") as f:
        text = f.read().decode("utf-8", errors="replace")
    text = re.sub(r"<!--.*?-->", "", text, flags=re.DOTALL)
    start = text.find("<execution")
    section = text.find("<parameters", start) if start >= 0 else -1
    if section < 0:
        return None
    value = "2"
    for tag in _XML_TAG.finditer(text, section):
        attrs = dict(_XML_ATTR.findall(tag["attrs"]))
        if tag["tag"] == "parameter" and attrs.get("key") == "Kernel":
            value = attrs.get("value", "")
            break
    try:
        return _KERNEL_CODES[int(float(value))]
    except (KeyError, ValueError):
        raise HistoryFormatError(f"{path}: <parameter key=\"Kernel\" value={value!r}/> "
                                 "(expected 1, cubic spline, or 2, Wendland)") from None


def _run_kernel(directory, casename):
    """(kernel, the file that says so) from Run.out, else the case XML, else (None, None).

    Run.out first: it records what ran, command-line options (``-wendland``) included.
    """
    folders = _run_folders(directory)
    for folder in folders:
        path = os.path.join(folder, "Run.out")
        if os.path.isfile(path):
            kernel = _kernel_from_run_out(path)
            if kernel:
                return kernel, path
    for folder in folders:
        named = [os.path.join(folder, f"{casename}{suffix}.xml") for suffix in ("", "_out")]
        others = sorted(glob.glob(os.path.join(glob.escape(folder), "*.xml")))
        for path in dict.fromkeys([p for p in named if os.path.isfile(p)] + others):
            kernel = _kernel_from_xml(path)
            if kernel:
                return kernel, path
    return None, None


#: flowstruct's kernel for each name DualSPHysics' users give (a .bi4 file or a PartVTK
#: series does not record it).
_DSPH_KERNELS = {"wendland": "wendland_c2", "wendland_c2": "wendland_c2",
                 "cubic": "cubic_spline", "cubic_spline": "cubic_spline"}


def dsph_kernel(kernel):
    """flowstruct's name of the DualSPHysics kernel ``kernel`` (a ValueError if unknown)."""
    name = _DSPH_KERNELS.get(str(kernel).lower())
    if name is None:
        raise ValueError(f"kernel={kernel!r}: expected one of {sorted(set(_DSPH_KERNELS))}")
    return name


def _resolve_kernel(kernel, directory, casename):
    """flowstruct's kernel: ``kernel`` as given, else the run's (a clear error if none)."""
    if kernel is not None:
        return dsph_kernel(kernel), "given"
    name, source = _run_kernel(directory, casename)
    if name is None:
        raise ValueError(
            f"{directory}: the .bi4 files do not record the kernel and no Run.out or case XML "
            "(<parameter key=\"Kernel\" value=\"1|2\"/>) was found beside them or in the two "
            "folders above; pass kernel=\"wendland_c2\" or kernel=\"cubic_spline\"")
    return name, source


# -- one part ---------------------------------------------------------------------------


def _read_piece(path, part):
    """(idp, pos (n, 3), vel (n, 3), rhop, press or None) of one file of a part."""
    _, item = _part_item(read_bi4_structure(path), path, part)
    arrays = item.arrays
    idp = read_bi4_array(item, "Idpd" if "Idpd" in arrays else "Idp")
    pos = read_bi4_array(item, "Posd" if "Posd" in arrays else "Pos")
    vel = read_bi4_array(item, "Vel")
    rhop = read_bi4_array(item, "Rhop" if "Rhop" in arrays else "Rho")
    press = read_bi4_array(item, "Press") if "Press" in arrays else None
    npok = item.value("Npok", idp.size)
    if not idp.size == pos.shape[0] == vel.shape[0] == rhop.size == npok:
        raise HistoryFormatError(f"{path}: arrays of {idp.size}, {pos.shape[0]}, "
                                 f"{vel.shape[0]}, {rhop.size} particles; Npok is {npok}")
    return idp.astype(np.int64), pos, vel, rhop, press


def _read_bi4_frame(paths, part, layout):
    """One part: (position, velocity, density, pressure) on the first part's particles, by
    Idp; a particle not in this part (excluded: PartOut) is NaN."""
    ids, axes = layout["ids"], layout["axes"]
    n, dimension = ids.size, len(axes)
    position, velocity = np.empty((n, dimension)), np.empty((n, dimension))
    density, pressure = np.empty(n), np.empty(n)
    seen = np.zeros(n, dtype=np.uint8)
    for path in paths:
        idp, pos, vel, rhop, press = _read_piece(path, part)
        rows = _rows(ids, idp, layout["contiguous"], path)
        outside, repeated = mark_rows(seen, rows)
        if outside:
            raise HistoryFormatError(
                f"{path}: {outside} particle id(s) (Idp) that are not in the first part; "
                "flowstruct takes the particles of the first part")
        if repeated:
            raise HistoryFormatError(f"{path}: particle ids (Idp) repeated within part {part}")
        scatter_rows(position, rows, pos, axes)
        scatter_rows(velocity, rows, vel, axes)
        density[rows] = rhop
        if press is None:  # PartVTK's Press: Tait's equation, the run's B, Gamma, RhopZero
            scatter_tait(pressure, rows, rhop, layout["eos"])
        else:
            pressure[rows] = press
    missing = seen == 0
    if missing.any():  # left the domain (PartOut) by this part
        for values in (position, velocity, density, pressure):
            values[missing] = np.nan
    return position, velocity, density, pressure


def _rows(ids, idp, contiguous, path):
    """The Dataset rows of the particles ``idp`` (out of range where unknown, for
    :func:`mark_rows` to count), or an error naming an id not in the first part."""
    if contiguous:  # ids == 0..n-1, DualSPHysics' own numbering without inlets
        return idp
    rows = np.minimum(np.searchsorted(ids, idp), ids.size - 1)
    unknown = ids[rows] != idp
    if np.any(unknown):
        raise HistoryFormatError(
            f"{path}: {int(unknown.sum())} particle id(s) (Idp, e.g. {idp[unknown][0]}) that "
            "are not in the first part; flowstruct takes the particles of the first part")
    return rows


def _read_bi4_frame_task(args):
    """The per-frame task (kept separate so tests can count the reads)."""
    paths, part, layout = args
    return _read_bi4_frame(paths, part, layout)


# -- the run ----------------------------------------------------------------------------


def open_dualsphysics_bi4(paths_or_dir, *, kernel=None, dimension=None, allow_partial=False):
    """Open DualSPHysics' ``.bi4`` output as a flowstruct Dataset, lazily.

    Parameters
    ----------
    paths_or_dir : str, path or list of them
        The run's ``data/`` folder (or the ``<case>_out`` folder above it), a glob such as
        ``"out/data/Part_*.bi4"`` or a list of part files. ``Part_Head.ibi4`` beside them
        is used for the constants where it is there; else the first part's own copy.
    kernel : str, optional
        "wendland_c2" / "cubic_spline" (or "Wendland" / "Cubic"). Default: the run's, from
        ``Run.out`` or the case XML in the data folder or the two above it; required
        (a ValueError says so) when neither is there.
    dimension : {2, 3}, optional
        Default: 2 where the files' ``Data2d`` is set (flowstruct's (x, y) are then
        DualSPHysics' (x, z)), else 3.
    allow_partial : bool
        Read a run with a missing part or an unreadable file with a warning rather than
        raising :class:`~flowstruct.io.readers.IncompleteOutputError`.

    Returns
    -------
    xarray.Dataset
        As :func:`flowstruct.io.readers.open_dualsphysics`: the first part's particles by Idp
        (boundary, ``Idp < CaseNfixed + CaseNmoving + CaseNfloat``, kind 1; fluid kind 0),
        masses ``MassBound`` / ``MassFluid``, times ``TimeStep``, ``spacing`` ``Dp``,
        ``smoothing_length`` ``H``, ``rho0`` ``RhopZero``. A particle that leaves the
        domain (``Npok < CaseNp``) is NaN from then on. Pressure is the files' ``Press``
        where stored, else Tait's ``B ((rho / RhopZero)^Gamma - 1)`` as PartVTK writes it.
    """
    paths = find_bi4_parts(paths_or_dir)
    if not paths:
        raise FileNotFoundError(f"{paths_or_dir}: no DualSPHysics Part_XXXX.bi4 files "
                                "(looked in the folder and in its data/ folder)")
    parts, problems = _scan_parts(_group_parts(paths))
    directory = os.path.dirname(os.path.abspath(paths[0]))
    report_incomplete(problems, allow_partial, f"DualSPHysics output {directory}")
    if not parts:
        raise HistoryFormatError(f"{directory}: no readable Part_XXXX.bi4 file")
    numbers = sorted(parts)
    first_root, _ = parts[numbers[0]][0]
    ctes = _constants(directory, first_root)
    _check_runs(parts, directory)
    times = np.array([parts[p][0][1].require("TimeStep") for p in numbers], dtype=np.float64)
    if np.any(np.diff(times) <= 0):
        raise HistoryFormatError(f"{directory}: TimeStep does not increase with the part "
                                 f"number ({dict(zip(numbers, times.tolist()))})")
    dimension = check_dimension(dimension if dimension is not None
                                else 2 if ctes.get("Data2d") else 3)
    kernel_name, kernel_source = _resolve_kernel(kernel, directory, ctes.get("CaseName", ""))
    first = _first_part(parts[numbers[0]], ctes)
    axes = np.array([0, 2] if dimension == 2 else [0, 1, 2])
    layout = {"ids": first["ids"], "axes": axes,
              "contiguous": first["contiguous"],
              "eos": (float(ctes["B"]), float(ctes["Gamma"]), float(ctes["RhopZero"]))}
    frames = [(tuple(item.path for _, item in parts[p]), p) for p in numbers]
    token = dask.base.tokenize("dualsphysics-bi4", frames, layout["axes"],
                               [os.path.getmtime(f) for fs, _ in frames for f in fs])
    shared = dask.delayed(layout, name=f"open_dualsphysics_bi4-{token}-layout", traverse=False)
    position, velocity, density, pressure = lazy_frames(
        _read_bi4_frame_task, [(fs, p, shared) for fs, p in frames], first["ids"].size,
        dimension, f"open_dualsphysics_bi4-{token}")
    attrs = _attrs(ctes, kernel_name, kernel_source, dimension, numbers, directory)
    return assemble(
        time=times, particle=first["ids"], position=position, velocity=velocity,
        density=density, pressure=pressure, mass=first["mass"], kind=first["kind"],
        parent=None, dimension=dimension, attrs=attrs)


def _check_runs(parts, directory):
    """Warn where the parts come from different runs (their RunCode differs)."""
    codes = {}
    for part, items in parts.items():
        code = items[0][0].value("RunCode", "")
        if code and code != "00000000":  # DualSPHysics blanks it with NoRtimes
            codes.setdefault(code, []).append(part)
    if len(codes) > 1:
        spans = "; ".join(f"{code}: parts {min(ps)}-{max(ps)}" for code, ps in codes.items())
        warnings.warn(f"{directory}: the parts come from {len(codes)} different runs "
                      f"(RunCode {spans}); a rerun into the same folder?", stacklevel=3)


def _first_part(items, ctes):
    """The particles of the first part: sorted ids, kinds and masses from Idp."""
    idp = np.concatenate([read_bi4_array(item, "Idpd" if "Idpd" in item.arrays else "Idp")
                          .astype(np.int64) for _, item in items])
    ids = np.sort(idp)
    if ids.size and np.any(np.diff(ids) == 0):
        raise HistoryFormatError(f"{items[0][1].path}: particle ids (Idp) repeat")
    n_bound = int(ctes["CaseNfixed"]) + int(ctes["CaseNmoving"]) + int(ctes["CaseNfloat"])
    fluid = ids >= n_bound
    kind = np.where(fluid, schema.KIND_FLUID, schema.KIND_BOUNDARY).astype(np.int8)
    mass = np.where(fluid, float(ctes["MassFluid"]), float(ctes["MassBound"]))
    if ctes.get("Splitting") and all("Mass" in item.arrays for _, item in items):
        per_file = np.concatenate([read_bi4_array(item, "Mass") for _, item in items])
        mass = per_file.astype(np.float64)[np.argsort(idp)]
    contiguous = bool(ids.size and ids[0] == 0 and ids[-1] == ids.size - 1)
    return {"ids": ids, "kind": kind, "mass": mass, "contiguous": contiguous}


def _attrs(ctes, kernel, kernel_source, dimension, numbers, directory):
    counts = [int(ctes[k]) for k in ("CaseNfixed", "CaseNmoving", "CaseNfloat", "CaseNfluid")]
    return {
        "title": "DualSPHysics output",
        "source": f"DualSPHysics .bi4 files {os.path.join(directory, 'Part_*.bi4')} "
                  f"({ctes.get('AppName', 'DualSPHysics')}), read by "
                  "flowstruct.open_dualsphysics",
        "kernel": kernel,
        "kernel_source": kernel_source,
        "dimension": dimension,
        "smoothing_length": float(ctes["H"]),
        "spacing": float(ctes["Dp"]),
        "precision": "float64",
        "dualsphysics_parts": np.asarray(numbers, dtype=np.int64),
        "dualsphysics_counts": np.asarray(counts, dtype=np.int64),
        "dualsphysics_counts_note": "CaseNfixed, CaseNmoving, CaseNfloat, CaseNfluid",
        "rho0": float(ctes["RhopZero"]),
    }


def check_given_constants(ds, *, spacing=None, smoothing_length=None, coefh=None, rho0=None,
                          time_out=None, times=None):
    """Refuse PartVTK's hand-typed numbers that contradict what the ``.bi4`` files record.

    ``spacing``, ``smoothing_length``, ``coefh`` and ``rho0`` may be given (a script
    written for PartVTK files) if they agree with ``Dp``, ``H`` and ``RhopZero`` to 1e-5;
    ``time_out`` / ``times`` are refused: each part records its own ``TimeStep``.
    """
    if time_out is not None or times is not None:
        raise ValueError("time_out= / times= are for PartVTK files: the .bi4 files record "
                         "each part's time (TimeStep); leave them out")
    dimension = ds.attrs["dimension"]
    given = {"spacing (Dp)": (spacing, ds.attrs["spacing"]),
             "smoothing_length (H)": (smoothing_length, ds.attrs["smoothing_length"]),
             "rho0 (RhopZero)": (rho0, ds.attrs["rho0"])}
    if coefh is not None:
        given["coefh (H / sqrt(dimension Dp^2))"] = (
            coefh, ds.attrs["smoothing_length"] / math.sqrt(dimension * ds.attrs["spacing"]**2))
    for name, (value, recorded) in given.items():
        if value is not None and not math.isclose(float(value), recorded, rel_tol=1e-5):
            raise ValueError(f"{name} = {value} given, but the .bi4 files record {recorded:.9g}"
                             "; leave it out to use the files' value")
