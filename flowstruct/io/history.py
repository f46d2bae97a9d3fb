"""Read particle histories into xarray, or build the same Dataset from arrays.

:func:`open_history` reads the CF-1.11 trajectory file that the solver writes
(layout in ``data_schema.md``, table in :mod:`solver.core.schema`) and presents it
as an :class:`xarray.Dataset` with dimensions ``time``, ``particle`` and ``space``.
:func:`from_arrays` (:mod:`flowstruct.io.arrays`) builds the same structure from in-memory
arrays, so analysis code can run on data that did not come from the solver.
"""

import os

from ..api import public


@public
def open_history(path, chunks=None, *, format=None, **reader_options):
    """Open a particle-history file, or another code's output, as an xarray Dataset.

    Parameters
    ----------
    path : str or os.PathLike, or a list of them
        A file written by :class:`solver.core.history.HistoryWriter`, or other codes'
        output (a file, a folder or a glob: PySPH, DualSPHysics, VTK XML series), whose
        format is told from the files' contents (:mod:`flowstruct.io.readers.detect`).
    format : str, optional
        Force a reader: "history", "pysph", "dualsphysics" or "vtk_xml".
    **reader_options
        Keywords of that reader where the files lack something (e.g. ``kernel``,
        ``smoothing_length``, ``spacing``, ``time_out``). Without ``format`` and reader
        options, those of an enclosing :func:`flowstruct.io.readers.detect.reader_options`
        block are used (the commands' ``--reader-option``).
    chunks : dict, int, str or None, optional
        None (default): read everything into memory (numpy-backed) and close the file.
        Otherwise the Dataset is lazy and dask-backed, with these chunks, given with
        the presented dimension names, e.g. ``{"time": 1}`` (one whole frame per
        chunk) or ``{"time": 10, "particle": 4096}``. A dimension not named is not
        split; ``{}`` uses the on-disk chunks; ``space`` is never split. Call
        ``ds.close()`` when done with a lazy Dataset.

    Returns
    -------
    xarray.Dataset
        Coordinates ``time`` (time,) [s], ``particle`` (particle,), ``space`` (space,)
        with labels "x", "y"[, "z"]; data variables ``position`` and ``velocity``
        (time, particle, space), ``density`` and ``pressure`` (time, particle),
        ``mass``, ``kind`` and, if the file has it, ``parent`` (particle,); if the file
        has the energy budget, ``kinetic_energy``, ``potential_energy``,
        ``compressional_energy`` and ``dissipated_energy`` (time,). A particle that does
        not exist in a frame is NaN there. ``ds.attrs`` holds the file's
        global attributes (the run parameters).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    HistoryFormatError
        If ``path`` is not a regular file (a FIFO, a device, a folder: before opening it),
        if the file is not netCDF, does not match the schema or holds values no run
        can have; the message names the file, the variable or attribute and what was
        expected (:mod:`flowstruct.io.checks`).

    Notes
    -----
    What is checked, and when:

    - before the file is opened: a regular file (``os.stat``);
    - before anything is read: no empty dimension (zero frames or particles), and no
      variable (nor, eager, all of them) larger than the file can hold;
    - fully at open (small): ``time`` (finite, strictly increasing), particle ids
      (unique), ``kind`` (known codes), ``mass`` (finite, > 0; >= 0 for tracers),
      some fluid or tracer particle, ``dimension`` (2 or 3), ``kernel``,
      ``smoothing_length`` (finite, > 0, between 1e-12 of the domain's extent and the
      extent, and a neighbour grid of at most 1e8 cells over the domain),
      ``domain_lower``/``domain_upper``, ``periodic`` (one flag per axis);
    - per-frame values (no inf; velocity, density, pressure within 1e30; density > 0;
      positions inside the declared domain, with a tolerance of half its extent, for the
      solver's histories, else spanning at most 1e12 smoothing lengths): every frame
      when eager; when lazy, the first and last frames at open and every other frame
      when its chunk is read (the error names the frame);
    - whole frames' positions (some particle exists, not all at one point, a neighbour
      grid of at most 1e8 cells over them): every frame when eager, the first and last
      frames when lazy (:meth:`flowstruct.io.checks.FrameBounds.check_positions`);
    - a chunk that cannot be read (a fletcher32 checksum mismatch, a truncated file) is
      a HistoryFormatError naming the variable and frames, at open or when read.

    Other codes' output is checked by its reader; ``ds.attrs["input_format"]`` says
    which format was read.
    """
    from .readers.detect import current_options, open_any

    context = current_options() if format is None and not reader_options else {}
    if isinstance(path, (str, os.PathLike)) and not any(c in os.fspath(path) for c in "*?[") \
            and not os.path.exists(path):
        # The wording of flowstruct's detection (solver.core.limits.regular_file), so that
        # every command says one thing: other codes' output is read here too.
        raise FileNotFoundError(f"{os.fspath(path)}: no such particle-output file")
    return open_any(path, format=format or context.get("format"), chunks=chunks,
                    context_options=context.get("options"), **reader_options)
