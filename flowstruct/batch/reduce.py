"""Batch reductions of many histories to Q-R PDFs and moments (Figs. 4-7), frame by frame.

:func:`reduce_histories` runs the Eulerian chain of ``flowstruct analyse`` on every selected
frame of every history, for every smoothing coefficient ``eps_A`` of eq. 28::

    frame -> velocity_gradient -> smooth_vgt(eps_A) -> normalise_vgt (eq. 29)
          -> invariants (eqs. 17-19) -> histogram counts + moment sums

and reduces the frames of each history to one Q-R joint PDF and its moments per ``eps_A``
(docs/method.md §4; the variance of ``R`` is Fig. 7's quantity).

Bounded memory. One task per (history, frame) opens the file itself, reads that frame,
and returns only small partial results: the histogram counts ``(eps_A, Q, R)`` and, per
``eps_A``, the sample count, mean and sum of squared deviations of ``Q`` and ``R``.
Histograms are additive (counts are summed, the PDF is normalised at the end) and the
moment partials are merged pairwise (Chan, Golub & LeVeque's update, exact up to
round-off, no samples kept), in a tree of dask tasks. A worker therefore never holds more
than one frame (plus the VGT chain's temporaries for it), whatever the length of the
history; frames never travel between workers, only file names and frame numbers.

Schedulers: dask's threads by default; a :class:`distributed.Client` (``client=``) for a
:class:`distributed.LocalCluster` with a memory limit per worker or a real cluster (the
files must then be readable at the same path on the workers).
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import os
from pathlib import Path

import numpy as np
import xarray as xr

from solver.core import limits
from solver.core.output_guard import atomic_output, check_outputs

from ..io.checks import check_analysis, check_bins
from ..io import HistoryFormatError, open_history
from ..eulerian.pdf import (
    AUTO_BINS_RULE,
    QRBins,
    auto_bins,
    coarsen_counts,
    is_auto,
    merge_partials,
    qr_bins,
    qr_partial,
)
from ..api import public

@dataclasses.dataclass(frozen=True, eq=False)
class _Chain:
    """What every frame task computes: the VGT chain over ``eps_A`` into ``bins``."""

    eps_A: tuple
    method: str
    iterations: int
    bins: QRBins
    numba_threads: int | None = None


# -- one frame ----------------------------------------------------------------------------


def _frame_partial(path, frame, chain):
    """Counts and moment partials of one frame of one history, for every ``eps_A``.

    Runs inside a worker: reads frame ``frame`` of ``path`` and nothing else. A failure
    is re-raised as a :class:`FrameReductionError` naming the file and the frame.
    """
    from ..gradients.search import NEIGHBOUR_CACHE

    try:
        return _frame_partial_unchecked(path, frame, chain)
    except HistoryFormatError:
        raise  # a damaged frame: bad input, named already
    except Exception as err:
        raise FrameReductionError(f"{path}, frame {frame}: {type(err).__name__}: {err}") \
            from err
    finally:
        # Frames are not revisited: drop the memoised neighbour lists (the VGT and the
        # smoothing of this frame shared them), so a worker holds one frame, not three.
        NEIGHBOUR_CACHE.clear()


class FrameReductionError(RuntimeError):
    """A frame of a history that could not be reduced (the message names both)."""


def _frame_partial_unchecked(path, frame, chain):
    from ..gradients import velocity_gradient

    if chain.numba_threads is not None:
        import numba

        numba.set_num_threads(int(chain.numba_threads))
    one = _read_frame(path, frame)
    A = velocity_gradient(one, method=chain.method)
    parts = [qr_partial(*_normalised_qr(A, one, eps, chain.iterations), chain.bins)
             for eps in chain.eps_A]
    return {"counts": np.stack([p["counts"] for p in parts]),
            "moments": np.stack([p["moments"] for p in parts], axis=1), "frames": 1}


def _normalised_qr(A, one, eps, iterations):
    """Q and R (flat float64) of the VGT ``A`` of the frame ``one``, smoothed (eq. 28)
    with ``eps`` and normalised (eq. 29)."""
    from ..eulerian.invariants import invariants
    from ..gradients import normalise_vgt, smooth_vgt

    # eps_A = 0 is the unsmoothed tensor (smooth_vgt returns it unchanged anyway).
    smoothed = smooth_vgt(A, one, eps, iterations) if eps > 0 and iterations > 0 else A
    # Without its coordinates (flags, ids): the same arithmetic, no index alignment
    # (which cost as much as the VGT itself on frames of ~30k particles).
    bare = xr.DataArray(smoothed.values, dims=smoothed.dims, attrs=smoothed.attrs)
    inv = invariants(normalise_vgt(bare))
    q = np.asarray(inv["Q"].values, dtype=np.float64).ravel()
    r = np.asarray(inv["R"].values, dtype=np.float64).ravel()
    return q, r


def _read_frame(path, frame):
    """Frame ``frame`` of the history ``path`` as a one-frame Dataset (``open_history``
    layout, ``time`` of length 1), read with netCDF4 alone.

    The file was checked against the schema by :func:`_inspect` before any task ran. A
    task opens the file, reads its frame and closes it: ``open_history`` costs more than
    the read (0.1-0.35 s on a 210-frame file: a dask graph per variable), and a file kept
    open keeps HDF5's chunk caches (up to 16 MB per variable), which grew a worker by
    about the size of every frame read.
    """
    import netCDF4

    from solver.core import layout
    from solver.core.netcdf_lock import NETCDF_LOCK

    from ..io import from_arrays

    # netCDF-C and HDF5 are not thread-safe: hold xarray's own lock for them, so that
    # the threads of a scheduler (or of xarray elsewhere in the process) take turns.
    with NETCDF_LOCK, netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}
        dim = int(attrs["dimension"])
        try:  # either on-disk layout, static values filled in (solver.core.layout)
            one = layout.read_frame(nc, frame, dim)
            mass, kind, ids = (np.asarray(nc[v][:]) for v in ("mass", "kind", "trajectory"))
        except (RuntimeError, OSError) as error:
            raise _damaged(nc, path, frame, error) from error
    _check_frame(one, path, frame, attrs, dim)
    kernel = attrs.pop("kernel")
    h = attrs.pop("smoothing_length")
    return from_arrays(one.position[None], one.velocity[None], mass, one.density[None], h,
                       time=[one.time],
                       kind=kind, particle=ids, kernel=kernel, **attrs)


def _check_frame(one, path, frame, attrs, dimension):
    """The per-frame value checks open_history applies
    (:class:`flowstruct.io.checks.FrameBounds`)."""
    from solver.core import schema

    from ..io import checks

    solver_made = str(attrs.get("source", "")).startswith(checks.SOLVER_SOURCE)
    domain = checks.domain_of(attrs, dimension, path) if solver_made else None
    declared = checks.domain_of(attrs, dimension, path)
    bounds = checks.FrameBounds(path, float(attrs["smoothing_length"]), domain, declared)
    columns = {**dict(zip(schema.POSITION_VARIABLES[dimension], one.position.T)),
               **dict(zip(schema.VELOCITY_VARIABLES[dimension], one.velocity.T)),
               "density": one.density, "pressure": one.pressure}
    for name, values in columns.items():
        bounds.check(name, np.asarray(values)[np.newaxis], frame)
    bounds.check_positions(np.asarray(one.position)[np.newaxis], frame)


def _damaged(nc, path, frame, error):
    """A HistoryFormatError naming the variable of frame ``frame`` that cannot be read."""
    name = "?"
    for candidate in nc.variables:
        try:
            var = nc[candidate]
            var[frame, ...] if var.ndim == 2 else var[...]
        except (RuntimeError, OSError):
            name = candidate
            break
    return HistoryFormatError(f"{path}: variable {name!r}, frame {frame}: cannot be read "
                              f"({error}: a damaged chunk, a checksum (fletcher32) mismatch "
                              "or a truncated file)")


def _merge_many(*parts):
    out = parts[0]
    for p in parts[1:]:
        out = merge_partials(out, p)
    return out


def _tree(parts, split_every=8):
    """A tree of delayed merges over ``parts`` (depth log_8 of the frames)."""
    import dask

    merge = dask.delayed(_merge_many, pure=True)
    while len(parts) > 1:
        parts = [merge(*parts[i:i + split_every]) for i in range(0, len(parts), split_every)]
    return parts[0]


# -- selection and validation ---------------------------------------------------------------


def parse_frames(text):
    """``"START:STOP[:STEP]"``, ``"K"`` or ``"K1,K2,..."`` (command line) to a selection."""
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [int(p) if p.strip() else None for p in text.split(":")]
            if len(parts) > 3:
                raise ValueError
            return slice(*parts)
        if "," in text:
            return [int(p) for p in text.split(",") if p.strip()]
        return [int(text)]
    except ValueError:
        raise ValueError(f"frames {text!r}: expected START:STOP[:STEP], K or K1,K2,... "
                         "(frame indices, negative from the end)") from None


def _select_frames(times, frames, time_range, path):
    """Indices of the selected frames of one history (``frames`` then ``time_range``)."""
    n = len(times)
    index = np.arange(n)
    if frames is not None:
        if isinstance(frames, slice):
            index = index[frames]
        else:
            sel = np.atleast_1d(np.asarray(frames))
            if sel.dtype.kind not in "iu":
                raise ValueError(f"{path}: frames must be integers or a slice, got {frames!r}")
            bad = sel[(sel >= n) | (sel < -n)]
            if bad.size:
                raise ValueError(f"{path}: frame(s) {bad.tolist()} out of range; the history "
                                 f"has {n} frames")
            index = index[sel]
    if time_range is not None:
        t0, t1 = time_range
        t = np.asarray(times)[index]
        keep = np.ones(t.shape, bool)
        # Frame times are k * interval in floating point (6 * 0.1 = 0.6000000000000001):
        # a bound given as 0.6 includes that frame.
        slack = 1e-9 * np.maximum(1.0, np.abs(t))
        if t0 is not None:
            keep &= t >= t0 - slack
        if t1 is not None:
            keep &= t <= t1 + slack
        index = index[keep]
    if index.size == 0:
        raise ValueError(f"{path}: no frame selected (frames={frames!r}, "
                         f"time_range={time_range!r}; the history has {n} frames, "
                         f"t = {times[0]:g} .. {times[-1]:g} s)")
    return [int(k) for k in index]


_RUN_ATTRS = ("scene", "alpha", "spacing", "smoothing_length", "neighbours", "c_s")


def _inspect(path, frames, time_range):
    """Check one history and return what the reduction needs to know about it."""
    path = os.fspath(path)
    ds = open_history(path, chunks={})  # FileNotFoundError / HistoryFormatError name it
    try:
        dimension = int(ds.attrs["dimension"])
        if dimension != 3:
            raise HistoryFormatError(f"{path}: a {dimension}D history; the Q-R plane needs "
                                     "3D invariants (R = -det A)")
        times = ds["time"].values
        index = _select_frames(times, frames, time_range, path)
        info = {"path": path, "frames": index, "times": times[index],
                "n_particles": ds.sizes["particle"],
                "n_fluid": int((ds["kind"].values == 0).sum())}
        for key in _RUN_ATTRS:
            if key in ds.attrs:
                value = ds.attrs[key]
                info[key] = value.item() if isinstance(value, np.generic) else value
    finally:
        ds.close()
    return info


def _coarsened(results, chain):
    """``bins="auto"``: the fine-grid counts of every run merged into
    :func:`flowstruct.eulerian.pdf.auto_bins` of the fewest samples of a (run, eps_A) PDF, the
    same edges for every run (so that their counts can be pooled)."""
    n = np.array([res["counts"].sum((1, 2)) for res in results]).ravel()
    k = auto_bins(int(n[n > 0].min()) if (n > 0).any() else 0)
    out = []
    for res in results:
        counts, q_edges, r_edges = coarsen_counts(res["counts"], chain.bins.q_edges,
                                                  chain.bins.r_edges, k)
        out.append({**res, "counts": counts})
    bins = QRBins(q_edges, r_edges, chain.bins.q_clip, chain.bins.r_clip)
    return out, dataclasses.replace(chain, bins=bins)


# -- the reduction --------------------------------------------------------------------------


@public
def reduce_histories(paths, eps_A=(0.0, 0.25, 0.5), *, method="corrected", frames=None,
                     time_range=None, bins=100, range=None, iterations=1, client=None,
                     progress=True, numba_threads=None, num_workers=None):
    """Reduce many histories to Q-R joint PDFs and moments over ``eps_A``, frame by frame.

    For every history and every ``eps_A``: the joint PDF of the normalised (eq. 29)
    invariants ``Q`` and ``R`` (eqs. 17-19) of the smoothed (eq. 28) VGT over every fluid
    particle of every selected frame (docs/method.md §4, Figs. 4-6), and the mean and
    variance of ``Q`` and ``R`` over the same samples (Fig. 7: ``R_var``). The same numbers
    as ``qr_pdf(inv, dims=("time", "particle"))`` and ``qr_moments(inv, dims=("time",
    "particle"))`` of the chain on the whole history (exact counts; moments to round-off),
    but computed one frame per task, so memory is bounded by one frame per worker (module
    docstring).

    Parameters
    ----------
    paths : path or sequence of paths
        3D particle histories (``data_schema.md``).
    eps_A : float or sequence of float, default (0, 0.25, 0.5)
        Smoothing coefficients of eq. 28 (0: no smoothing).
    method : {"corrected", "sph"}
        The VGT estimate (:func:`flowstruct.velocity_gradient`).
    frames : int, sequence of int or slice, optional
        Frames of each history (indices, negative from the end); default all.
    time_range : (float or None, float or None), optional
        Keep the (selected) frames with ``t0 <= time <= t1`` [s] (to 1e-9 relative, so
        that a bound equal to an output time includes that frame).
    bins, range
        As for :func:`flowstruct.qr_pdf` (default 100 bins over ``Q_RANGE`` and
        ``R_RANGE``); ``bins="auto"`` (:func:`flowstruct.eulerian.pdf.auto_bins`) takes the fewest
        samples of a run's PDF, the same bins for every run.
    iterations : int, default 1
        Smoothing passes (:func:`flowstruct.smooth_vgt`).
    client : distributed.Client, optional
        Compute on this client's cluster; default dask's threaded scheduler.
    progress : bool, default True
        The progress on stderr over the frames (threaded scheduler) or over the tasks
        (with a client): tqdm on a terminal, a plain line every 10% or 30 s in a log
        (:func:`solver.core.progress.progress_bar`).
    numba_threads : int, optional
        numba threads inside each task (e.g. 1 for single-threaded distributed workers).
    num_workers : int, optional
        Threads of the threaded scheduler (default dask's, the number of cores).

    Returns
    -------
    xarray.Dataset
        Dims ``(run, eps_A, Q, R)``: ``qr_pdf`` (float64, integrates to 1 over Q-R for each
        run and eps_A; NaN where no sample), ``qr_counts`` (int64); ``(run, eps_A)``:
        ``n_samples`` (in range), ``count`` (finite Q and R), ``Q_mean``, ``Q_var``,
        ``R_mean``, ``R_var`` (population variances, ddof 0); ``(run,)`` coordinates
        ``history`` (path), ``n_frames``, ``t_start``, ``t_end`` and the runs' ``scene``,
        ``alpha``, ``spacing``, ... attributes; ``Q_edges(Q_edge)``, ``R_edges(R_edge)``.
        ``run`` is labelled by the file stems (the paths if stems repeat).

    Raises
    ------
    FileNotFoundError, flowstruct.HistoryFormatError, ValueError
        Before any work, naming the file: a missing file, a file that is not a 3D
        history, an empty frame selection.
    RuntimeError
        A frame that fails during the reduction, naming the file and frame.
    """
    import dask

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ValueError("no history given")
    eps = check_analysis(eps_A, iterations, method)
    if not is_auto(bins):
        check_bins(bins)
    chain = _Chain(eps, method, int(iterations), qr_bins(bins, range), numba_threads)
    infos = [_inspect(p, frames, time_range) for p in paths]

    task = dask.delayed(_frame_partial, pure=True)
    totals = []
    for r, info in enumerate(infos):
        parts = [task(info["path"], k, chain, dask_key_name=f"qr-frame-{r}-{k}")
                 for k in info["frames"]]
        totals.append(_tree(parts))
    n_frames = sum(len(i["frames"]) for i in infos)
    try:
        if client is not None:
            futures = client.compute(totals)
            if progress:
                _client_progress(futures)
            results = client.gather(futures)
        else:
            results = _compute_threaded(totals, n_frames, num_workers, progress)
    except (FrameReductionError, HistoryFormatError):
        raise
    except Exception as err:  # e.g. a worker lost: no single frame to blame
        raise RuntimeError(f"{', '.join(paths)}: the reduction failed: "
                           f"{type(err).__name__}: {err}") from err
    if chain.bins.auto:
        results, chain = _coarsened(results, chain)
        out = _assemble(infos, results, chain, frames, time_range)
        out.attrs["bins_rule"] = AUTO_BINS_RULE
        return out
    return _assemble(infos, results, chain, frames, time_range)



def _compute_threaded(totals, n_frames, num_workers, progress):
    """``dask.compute`` on the threaded scheduler, in a pool of its own that is shut down
    (waiting) before returning or raising: when one frame fails, the frames still being
    read must not go on behind the caller's back, since netCDF-C and HDF5 are not
    thread-safe and the caller may open or write a file next."""
    from concurrent.futures import ThreadPoolExecutor

    import dask

    workers = int(num_workers) if num_workers is not None else (os.cpu_count() or 1)
    pool = ThreadPoolExecutor(max(1, workers))
    try:
        with _FrameBar(n_frames, progress):
            return dask.compute(*totals, scheduler="threads", pool=pool)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

class _FrameBar:
    """The progress over the frame tasks of the threaded scheduler (a dask callback):
    :func:`solver.core.progress.progress_bar`, tqdm on a terminal, plain lines in a log."""

    def __init__(self, total, enabled):
        self.total, self.enabled = total, enabled

    def __enter__(self):
        if not self.enabled:
            return self
        from dask.callbacks import Callback

        from solver.core.progress import progress_bar

        bar = progress_bar(self.total, "Q-R PDFs", "frame")

        def posttask(key, result, dsk, state, worker_id):
            name = key[0] if isinstance(key, tuple) else key
            if isinstance(name, str) and name.startswith("qr-frame-"):
                bar.update(1)

        self.bar = bar
        self.callback = Callback(posttask=posttask)
        self.callback.__enter__()
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self.callback.__exit__(*exc)
            self.bar.close()
        return False


def _client_progress(futures):
    """Wait for ``futures`` on a dask.distributed cluster, showing the progress over all
    their tasks (the frames and the merges) through
    :func:`solver.core.progress.progress_bar`: distributed's own text bar writes carriage
    returns to stdout, which would mix with the command's output and pile up in a log."""
    from distributed.diagnostics.progressbar import TextProgressBar

    from solver.core.progress import progress_bar

    class _Bar(TextProgressBar):
        reporter = None  # made at the first report, which gives the number of tasks

        def _draw_bar(self, remaining, all, **kwargs):
            if self.reporter is None:
                self.reporter = progress_bar(all, "Q-R PDFs", "task")
            self.reporter.update(all - remaining - self.reporter.n)

        def _draw_stop(self, **kwargs):
            if self.reporter is not None:
                self.reporter.close()

    _Bar(futures)  # blocks until every future is done (or one fails)


def _assemble(infos, results, chain, frames, time_range):
    """The reduced Dataset (:func:`reduce_histories`' Returns) from the merged partials."""
    bins = chain.bins
    unit = {"units": "1"}
    ds = xr.Dataset(
        {**_reduced_variables(results, bins),
         "Q_edges": ("Q_edge", bins.q_edges, {"long_name": "Q bin edges", **unit}),
         "R_edges": ("R_edge", bins.r_edges, {"long_name": "R bin edges", **unit})},
        coords={
            **_run_coords(infos),
            "eps_A": ("eps_A", np.asarray(chain.eps_A),
                      {"long_name": "VGT smoothing coefficient eps_A (eq. 28)", **unit}),
            "Q": ("Q", 0.5 * (bins.q_edges[1:] + bins.q_edges[:-1]),
                  {"long_name": "second invariant Q of the normalised VGT (bin centre)",
                   **unit}),
            "R": ("R", 0.5 * (bins.r_edges[1:] + bins.r_edges[:-1]),
                  {"long_name": "third invariant R of the normalised VGT (bin centre)",
                   **unit}),
        },
    )
    ds.attrs = _reduction_attrs(chain, frames, time_range)
    return ds


def _reduced_variables(results, bins):
    """PDFs, counts and moments (run, eps_A[, Q, R]) from the runs' merged partials."""
    counts = np.stack([res["counts"] for res in results])  # (run, eps_A, Q, R)
    mom = np.stack([res["moments"] for res in results])  # (run, field, eps_A)
    n = mom[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        n_nan = np.where(n > 0, n, np.nan)
        q_mean = np.where(n > 0, mom[:, 1], np.nan)
        r_mean = np.where(n > 0, mom[:, 3], np.nan)
        q_var, r_var = mom[:, 2] / n_nan, mom[:, 4] / n_nan
        n_in = counts.sum((2, 3))
        area = np.outer(np.diff(bins.q_edges), np.diff(bins.r_edges))
        pdf = counts / (np.where(n_in > 0, n_in, np.nan)[..., None, None] * area)
    dims4, dims2 = ("run", "eps_A", "Q", "R"), ("run", "eps_A")
    unit = {"units": "1"}
    edges = {"Q_edges": bins.q_edges, "R_edges": bins.r_edges}
    return {
        "qr_pdf": (dims4, pdf, {"long_name": "joint PDF of the normalised invariants Q, "
                                "R over the frames (Figs. 4-6)", "units": "1",
                                "reduced_dims": "time particle", **edges}),
        "qr_counts": (dims4, counts, {"long_name": "joint histogram counts of the "
                                      "normalised invariants Q, R"}),
        "n_samples": (dims2, n_in, {"long_name": "particles in the histogram range"}),
        "count": (dims2, n.astype(np.int64), {"long_name": "particles with finite Q and R"}),
        "Q_mean": (dims2, q_mean, {"long_name": "mean of Q of the normalised VGT", **unit}),
        "Q_var": (dims2, q_var, {"long_name": "variance of Q of the normalised VGT", **unit}),
        "R_mean": (dims2, r_mean, {"long_name": "mean of R of the normalised VGT", **unit}),
        "R_var": (dims2, r_var, {"long_name": "variance of R of the normalised VGT "
                                 "(Fig. 7)", **unit}),
    }


def _run_coords(infos):
    """The ``run`` coordinates: labels, files, frames reduced and the runs' attributes."""
    stems = [Path(i["path"]).stem for i in infos]
    labels = stems if len(set(stems)) == len(stems) else [i["path"] for i in infos]
    run_coords = {
        "run": ("run", labels, {"long_name": "reduced history"}),
        "history": ("run", [i["path"] for i in infos], {"long_name": "particle-history file"}),
        "n_frames": ("run", [len(i["frames"]) for i in infos],
                     {"long_name": "frames reduced"}),
        "t_start": ("run", [float(i["times"][0]) for i in infos],
                    {"long_name": "time of the first frame reduced", "units": "s"}),
        "t_end": ("run", [float(i["times"][-1]) for i in infos],
                  {"long_name": "time of the last frame reduced", "units": "s"}),
        "n_fluid": ("run", [i["n_fluid"] for i in infos],
                    {"long_name": "fluid particles in the history"}),
    }
    for key in _RUN_ATTRS:
        if all(key in i for i in infos):
            units = {"spacing": "m", "smoothing_length": "m", "c_s": "m s-1"}.get(key, "1")
            attrs = {"long_name": f"history attribute {key}"}
            if key != "scene":
                attrs["units"] = units
            run_coords[key] = ("run", [i[key] for i in infos], attrs)
    return run_coords


def _reduction_attrs(chain, frames, time_range):
    """The reduced Dataset's global attributes: provenance and the chain's settings."""
    try:
        version = importlib.metadata.version("flowstruct")
    except importlib.metadata.PackageNotFoundError:  # a source tree that is not installed
        version = "unknown"
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {
        "title": "Q-R joint PDFs and moments of the normalised VGT (flowstruct pdf)",
        "source": f"flowstruct {version}",
        "history": f"{stamp} flowstruct.batch.reduce_histories",
        "vgt_method": chain.method,
        "smoothing_iterations": int(chain.iterations),
        "frames": "all" if frames is None else _frames_text(frames),
        "time_range": "all" if time_range is None else
                      " ".join("none" if t is None else f"{t:g}" for t in time_range),
        "reduced_dims": "time particle",
        "moments": "population (ddof 0) over every finite sample of the selected frames; "
                   "the PDF over the samples in the bin range",
    }


def _frames_text(frames):
    if isinstance(frames, slice):
        return ":".join("" if v is None else str(v)
                        for v in (frames.start, frames.stop, frames.step))
    return ",".join(str(int(k)) for k in np.atleast_1d(frames))


def zlib_encoding(ds):
    """The history's codec (zlib, level :data:`solver.core.history.COMPLEVEL`, byte shuffle)
    for every numeric variable of ``ds`` that has no filter of its own (strings: none)."""
    from solver.core.history import COMPLEVEL

    encoding = {}
    for name, var in ds.variables.items():
        given = var.encoding
        if var.ndim == 0 or var.dtype.kind not in "biuf" or "zlib" in given \
                or "compression" in given:
            continue
        encoding[name] = {"zlib": True, "complevel": COMPLEVEL, "shuffle": True}
    return encoding


def write_netcdf(ds, out, verify=None, *, overwrite=True):
    """Write ``ds`` to ``out`` atomically: a temporary file beside it, then a rename
    (:func:`solver.core.output_guard.atomic_output`; the folder is created if missing),
    compressed as the history is (zlib with byte shuffle, :func:`zlib_encoding`).

    A failure (or Ctrl-C) leaves no half-written ``out`` (an older ``out`` stays).
    ``verify(tmp_path)``, if given, runs on the written temporary file before the rename
    (its exception leaves ``out`` untouched). Without ``overwrite`` an existing ``out`` is
    refused (OutputExistsError). A full disk is raised as DiskFullError ("no space left on
    DEVICE writing FILE") rather than netCDF's "HDF error".
    """
    out = Path(out)
    if not overwrite:
        check_outputs([out], overwrite=False)
    with atomic_output(out, overwrite=overwrite) as tmp:
        ds.to_netcdf(tmp, encoding=zlib_encoding(ds))
        if verify is not None:
            verify(tmp)
    return out


# -- clusters -----------------------------------------------------------------------------


def make_client(scheduler=None, n_workers=None, threads_per_worker=1, memory_limit="auto"):
    """A :class:`distributed.Client`: of the scheduler at ``scheduler`` (a real cluster),
    else of a new :class:`distributed.LocalCluster` of processes.

    The caller closes it (``client.close()``; a local cluster closes with its client).
    ``n_workers`` and ``threads_per_worker`` are refused beyond ``MAX_WORKERS`` and
    ``MAX_THREADS`` (:mod:`solver.core.limits`) before anything starts.
    """
    from distributed import Client, LocalCluster

    if threads_per_worker is not None:
        limits.check_count("threads_per_worker", threads_per_worker, limits.MAX_THREADS, 1)
    if n_workers is not None:
        limits.check_count("n_workers", n_workers, limits.MAX_WORKERS, 1)
    if scheduler:
        return Client(scheduler)
    if n_workers is None:
        n_workers = max(1, (os.cpu_count() or 1) // max(1, int(threads_per_worker)))
    cluster = LocalCluster(n_workers=int(n_workers), threads_per_worker=int(threads_per_worker),
                           processes=True, memory_limit=memory_limit, dashboard_address=None)
    client = Client(cluster)
    client._flowstruct_cluster = cluster  # closed with the client (see close_client)
    return client


def close_client(client):
    cluster = getattr(client, "_flowstruct_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


# -- for people -------------------------------------------------------------------------


def summary_table(ds, dims=("run",)) -> str:
    """Lines ``<dims> eps_A count R_var Q_var`` of a reduced Dataset, for people."""
    lines = []
    stacked = ds[["count", "R_var", "Q_var"]].stack(_row=[*dims, "eps_A"])
    for k in range(stacked.sizes["_row"]):
        row = stacked.isel(_row=k)
        label = " ".join(f"{d}={row[d].values.item()}" for d in (*dims, "eps_A"))
        lines.append(f"{label:48s} samples {int(row['count']):>12,d}  "
                     f"R_var {float(row['R_var']):.4e}  Q_var {float(row['Q_var']):.4e}")
    return "\n".join(lines)
