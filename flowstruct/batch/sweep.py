"""Parameter sweeps: solver runs over scene parameters (alpha), analysis over eps_A (Figs. 6-7).

:func:`run_sweep` runs one scene for every value of one or more scene parameters (dotted
keys, e.g. ``numerics.alpha``, the artificial viscosity of docs/method.md §1) in
parallel on a :mod:`distributed` cluster: a :class:`distributed.LocalCluster` of worker
processes by default (each solver run in its own process, with ``threads_per_worker``
numba threads), or the scheduler of a real cluster. Each run writes one history named
after its values, e.g. ``DIR/dam_break_3d_alpha_0.1.nc``.

:func:`analyse_sweep` reduces those histories over the analysis parameter ``eps_A``
(eq. 28) with :func:`flowstruct.batch.reduce.reduce_histories`, giving one Dataset with dims
``(alpha, eps_A, Q, R)`` for the PDFs (Fig. 6: :func:`flowstruct.plot.plot_pdf_grid`)
and ``(alpha, eps_A)`` for the moments (Fig. 7: ``R_var`` with
:func:`flowstruct.plot.plot_variance`); :func:`variance_trend` says whether ``R_var``
falls as ``eps_A`` and as ``alpha`` grow, the trend the paper reports.

A parameter's dim is the last part of its dotted key (``numerics.alpha -> alpha``,
``fluid.c_s -> c_s``), or the whole key with ``_`` for ``.`` if two keys end alike.
"""

from __future__ import annotations

import itertools
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import xarray as xr

from .reduce import close_client, make_client, reduce_histories
from ..io.checks import refuse_overwrite, save_figure
from ..io import HistoryFormatError
from ..api import public

#: Run facts kept per sweep point (from :class:`solver.RunSummary`).
_RUN_FIELDS = ("status", "steps", "frames", "simulated_time", "wall_seconds",
               "particle_steps_per_second")


def dim_names(keys):
    """The dim of each dotted scene key: its last part, the whole key if two clash."""
    keys = list(keys)
    last = [k.split(".")[-1] for k in keys]
    names = [s if last.count(s) == 1 and not s.isdigit() else k.replace(".", "_")
             for s, k in zip(last, keys)]
    if len(set(names)) != len(names):
        raise ValueError(f"parameters {keys} give repeated dim names {names}")
    return names


def _value_text(value):
    """A parameter value as it appears in a file name."""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-") or "value"


def parse_param(text):
    """``"numerics.alpha=0.05,0.1,0.3"`` -> ``("numerics.alpha", [0.05, 0.1, 0.3])``.

    Each value is read as TOML, as ``--set`` does (commas inside ``[...]`` do not split).
    """
    from solver import parse_override

    key, sep, raw = str(text).partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise ValueError(f"--param {text!r}: expected KEY=V1,V2,..., e.g. "
                         "numerics.alpha=0.05,0.1,0.3")
    items, depth, start = [], 0, 0
    for i, ch in enumerate(raw + ","):
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            items.append(raw[start:i].strip())
            start = i + 1
    items = [item for item in items if item]
    values = [parse_override(f"{key}={item}")[1] for item in items]
    if len(values) != len(set(map(repr, values))):
        raise ValueError(f"--param {text!r}: repeated values")
    return key, values


def _coordinate(values):
    """Coordinate values: the numbers or strings themselves, else (vectors) their text."""
    if all(np.ndim(v) == 0 for v in values):
        return np.asarray(values)
    return np.array([str(v) for v in values])


def _base_scene(scene, overrides):
    import solver
    from solver import Scene, scene_from_toml

    if isinstance(scene, Scene):
        if overrides:
            scene = scene_from_toml(scene.toml_text, name=scene.name, source=scene.source,
                                    overrides=overrides)
        return scene
    return solver.load_scene(scene, overrides=overrides)


def _run_one(scene, out, threads, labels, overwrite=True):
    """One solver run of the sweep (in a worker process): the history and its summary.

    With ``overwrite`` a run replaces its history when it completes; one that does not
    leaves the old history as it was and its own beside it (``NAME.partial.nc``: the
    summary's ``out``, which the result's ``history`` then names)."""
    import netCDF4

    import solver
    from solver.core.netcdf_lock import NETCDF_LOCK

    status, message = "completed", ""
    try:
        summary = solver.run(scene, out, progress=False, threads=threads,
                             overwrite=overwrite)
    except solver.SimulationError as err:  # the history holds the last good state
        summary = err.summary
        status, message = "unstable", str(err)
    out = summary.out
    # Where the file came from, in the file: the sweep's parameter values. A run that
    # stopped before its first frame has no file.
    if summary.frames and os.path.exists(out):
        with NETCDF_LOCK, netCDF4.Dataset(out, "a") as nc:
            nc.setncattr("sweep_parameters", " ".join(f"{k}={v}" for k, v in labels.items()))
    result = {f: getattr(summary, f) for f in _RUN_FIELDS}
    result.update(status=status if status != "completed" else summary.status,
                  message=message or summary.message, history=str(out))
    return result


@public
def run_sweep(scene, params, out_dir, *, overrides=None, client=None, scheduler_address=None,
              n_workers=None, threads_per_worker=1, memory_limit="auto", progress=True,
              overwrite=True, outputs=()):
    """Run ``scene`` for every combination of the values in ``params``, in parallel.

    Parameters
    ----------
    scene : str, path or solver.scene.Scene
        A bundled scene name, a scene TOML file or a scene object.
    params : mapping of str to sequence
        Dotted scene keys to their values, e.g. ``{"numerics.alpha": [0.05, 0.1, 0.3]}``;
        several keys give their outer product.
    out_dir : path
        Where the histories go, ``<scene>_<dim>_<value>[_<dim>_<value>...].nc``
        (replaced if they exist, with ``overwrite``).
    overrides : mapping, optional
        Further overrides for every run (``{"spacing": 0.08, "end_time": 2.0}``).
    client : distributed.Client, optional
        Run on this client's cluster. Otherwise a client of ``scheduler_address`` (a real
        cluster: the scene and ``out_dir`` must be reachable from its workers), else of a
        new LocalCluster of ``n_workers`` processes (default: as many as runs, at most
        cores / ``threads_per_worker``), closed on return.
    threads_per_worker : int, default 1
        numba threads of each run (and dask threads of each local worker).
    memory_limit : str or float, default "auto"
        Memory limit of each local worker.
    progress : bool, default True
        The progress over the runs on stderr (tqdm on a terminal, a plain line every 10%
        or 30 s in a log: :func:`solver.core.progress.progress_bar`).
    overwrite : bool, default True
        Replace histories that exist (each when its run completes: one that does not
        leaves the old file and its own ``NAME.partial.nc`` beside it). Without it
        (``flowstruct sweep`` without ``--overwrite``) an existing history is refused
        before any run (OutputExistsError).
    outputs : iterable of paths
        The caller's further outputs (``sweep.nc``, the figures), checked with the
        histories before any run: none may be one of them or the scene file, nor exist
        without ``overwrite``.

    Returns
    -------
    xarray.Dataset
        Dims: one per parameter (``alpha``, ...), coordinates the values (attribute
        ``scene_key`` the dotted key). Variables ``history`` (path), ``status``
        ("completed", "unstable", "interrupted"), ``steps``, ``frames``,
        ``simulated_time``, ``wall_seconds``, ``particle_steps_per_second``. Attributes
        ``scene``, ``scene_source``, ``overrides``. Pass it to :func:`analyse_sweep`.

    Raises
    ------
    solver.SceneError
        Before any run, for a bad key or value (every combination is checked first).
    OutputExistsError, ValueError
        Before any run, for the outputs (:func:`flowstruct.io.checks.refuse_overwrite`).
    """
    keys, values, dims, base, jobs = _plan(scene, params, out_dir, overrides,
                                           (overwrite, outputs))
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    own = client is None
    if own:
        workers = n_workers or max(1, min(len(jobs), (os.cpu_count() or 1)
                                          // max(1, int(threads_per_worker))))
        client = make_client(scheduler_address, workers, threads_per_worker, memory_limit)
    try:
        results = _run_jobs(client, jobs, (int(threads_per_worker), overwrite), progress,
                            base.name)
    finally:
        if own:
            close_client(client)
    runs = _runs_dataset(results, dims, keys, values)
    runs.attrs = {"scene": base.name, "scene_source": base.source,
                  "overrides": " ".join(f"{k}={v}" for k, v in (overrides or {}).items()),
                  "sweep_parameters": " ".join(f"{d}={k}" for d, k in zip(dims, keys))}
    unstable = [r["history"] for r in results if r["status"] != "completed"]
    if unstable:
        import warnings

        warnings.warn(f"runs not completed (their histories end early): {unstable}",
                      RuntimeWarning, stacklevel=2)
    return runs


def check_sweep(scene, params, out_dir, *, overrides=None, overwrite=True, outputs=()):
    """Every check :func:`run_sweep` makes before any run (the scene for every point, the
    history names, the outputs), without starting a cluster; returns the history paths."""
    return [job[1] for job in _plan(scene, params, out_dir, overrides,
                                    (overwrite, outputs))[4]]


def _plan(scene, params, out_dir, overrides, guard):
    """(keys, values, dims, base scene, jobs) of a sweep, checked; ``guard``: (overwrite,
    further outputs) for :func:`flowstruct.io.checks.refuse_overwrite` over the histories
    and those outputs (none the scene file)."""
    overwrite, outputs = guard
    keys, values = _sweep_values(params)
    dims = dim_names(keys)
    base = _base_scene(scene, dict(overrides or {}))
    jobs = _sweep_jobs(base, keys, values, dims, Path(out_dir))
    scene_file = [base.source] if base.source and os.path.isfile(base.source) else []
    refuse_overwrite([job[1] for job in jobs] + [Path(p) for p in outputs], scene_file,
                     overwrite=overwrite)
    return keys, values, dims, base, jobs


def _sweep_values(params):
    """The dotted keys of ``params`` and each key's list of values (none empty)."""
    if not isinstance(params, Mapping) or not params:
        raise ValueError("params must map dotted scene keys to lists of values, e.g. "
                         "{'numerics.alpha': [0.05, 0.1, 0.3]}")
    keys = list(params)
    values = [list(np.atleast_1d(params[k]).tolist()) if not isinstance(params[k], list)
              else list(params[k]) for k in keys]
    for k, v in zip(keys, values):
        if not v:
            raise ValueError(f"params[{k!r}]: no values")
    return keys, values


def _sweep_jobs(base, keys, values, dims, out_dir):
    """(scene, history path, {key: value}) of every point of the outer product, each
    scene checked now, not in a worker half-way through the sweep."""
    from solver import scene_from_toml

    jobs = []
    for combo in itertools.product(*values):
        point = scene_from_toml(base.toml_text, name=base.name, source=base.source,
                                overrides=dict(zip(keys, combo)))
        stem = "_".join([base.name] + [f"{d}_{_value_text(v)}" for d, v in zip(dims, combo)])
        jobs.append((point, out_dir / f"{stem}.nc", dict(zip(keys, combo))))
    if len({str(j[1]) for j in jobs}) != len(jobs):
        raise ValueError(f"parameter values give clashing file names: {[str(j[1]) for j in jobs]}")
    return jobs


def _run_jobs(client, jobs, how, progress, name):
    """Every job's :func:`_run_one` result, in the jobs' order (``how``: numba threads and
    overwrite); the first failure cancels the rest and is raised as a RuntimeError naming
    the point and its file."""
    from distributed import as_completed

    threads, overwrite = how
    futures = [client.submit(_run_one, point, str(out), threads, labels, overwrite,
                             key=f"sweep-run-{i}", pure=False)
               for i, (point, out, labels) in enumerate(jobs)]
    from solver.core.progress import progress_bar

    # tqdm on a terminal, plain lines in a log (solver.core.progress), nothing without it
    bar = progress_bar(len(futures), f"sweep {name}", "run", enabled=progress)
    results = {}
    for future in as_completed(futures):
        i = futures.index(future)
        try:
            results[i] = future.result()
        except Exception as err:
            for f in futures:
                f.cancel()
            raise RuntimeError(f"sweep run {jobs[i][2]} -> {jobs[i][1]}: "
                               f"{type(err).__name__}: {err}") from err
        bar.set_postfix_str(f"{jobs[i][1].name}: {results[i]['status']}")
        bar.update(1)
    bar.close()
    return [results[i] for i in range(len(jobs))]


def _runs_dataset(results, dims, keys, values):
    """The runs' facts on the parameter dims (:func:`run_sweep`'s Returns, no attrs)."""
    shape = tuple(len(v) for v in values)
    data = {}
    for field in ("history", *_RUN_FIELDS):
        flat = [result[field] for result in results]
        data[field] = (dims, np.array(flat, dtype=object if isinstance(flat[0], str)
                                      else None).reshape(shape))
    runs = xr.Dataset(data, coords={
        d: (d, _coordinate(v), {"long_name": f"scene parameter {k}", "scene_key": k})
        for d, k, v in zip(dims, keys, values)})
    runs["history"].attrs = {"long_name": "particle-history file of the run"}
    runs["simulated_time"].attrs = {"units": "s", "long_name": "simulated time reached"}
    runs["wall_seconds"].attrs = {"units": "s", "long_name": "wall-clock time of the run"}
    return runs


def _paths_by_point(runs, dim, by):
    """(dims, coordinate arrays, flat list of paths) from any accepted ``runs`` form."""
    if isinstance(runs, xr.Dataset):
        hist = runs["history"]
        dims = list(hist.dims)
        stacked = hist.stack(_point=dims) if len(dims) > 1 else hist.rename({dims[0]: "_point"})
        coords = {d: (stacked[d].values if len(dims) > 1 else hist[d].values) for d in dims}
        paths = [str(p) for p in stacked.values]
        attrs = {d: dict(runs[d].attrs) for d in dims}
        extra = {v: runs[v] for v in ("status",) if v in runs}
        return dims, coords, paths, attrs, extra
    if isinstance(runs, Mapping):
        name = dim or "alpha"
        items = list(runs.items())
        values = np.asarray([k for k, _ in items])
        return [name], {name: values}, [os.fspath(p) for _, p in items], {name: {}}, {}
    # A sequence of paths: the coordinate from each file's attribute ``by``.
    from ..io import open_history

    paths = [os.fspath(p) for p in ([runs] if isinstance(runs, (str, os.PathLike)) else runs)]
    values = []
    for p in paths:
        ds = open_history(p, chunks={})
        try:
            if by not in ds.attrs:
                raise HistoryFormatError(f"{p}: no global attribute {by!r} to sort the "
                                         "sweep by; pass {value: path} instead")
            v = ds.attrs[by]
            values.append(v.item() if isinstance(v, np.generic) else v)
        finally:
            ds.close()
    if len(set(values)) != len(values):
        raise ValueError(f"histories share values of {by!r}: {dict(zip(paths, values))}")
    name = dim or by
    order = np.argsort(values, kind="stable")
    return ([name], {name: np.asarray(values)[order]}, [paths[i] for i in order],
            {name: {"long_name": f"history attribute {by}"}}, {})


@public
def analyse_sweep(runs, eps_A=(0.0, 0.25, 0.5), *, dim=None, by="alpha", client=None,
                  **reduce_kwargs):
    """Reduce a sweep's histories over ``eps_A`` to one Dataset with the parameters as dims.

    Parameters
    ----------
    runs : xarray.Dataset, mapping or sequence of paths
        The result of :func:`run_sweep`; or ``{value: path}`` (the dim is ``dim``,
        default ``"alpha"``); or history paths whose global attribute ``by`` (default
        ``"alpha"``, which every solver history has) gives the coordinate, e.g. the
        Test Case I runs made one by one with ``flowstruct run``.
    eps_A : sequence of float, default (0, 0.25, 0.5)
        The smoothing coefficients of eq. 28.
    client : distributed.Client, optional
        As for :func:`flowstruct.batch.reduce.reduce_histories` (default: threads).
    **reduce_kwargs
        ``method``, ``frames``, ``time_range``, ``bins``, ``range``, ``iterations``,
        ``progress``, ``numba_threads``, ... of :func:`~flowstruct.batch.reduce.reduce_histories`.

    Returns
    -------
    xarray.Dataset
        ``qr_pdf``, ``qr_counts`` with dims ``(<params>, eps_A, Q, R)``; ``R_var`` (Fig.
        7), ``R_mean``, ``Q_var``, ``Q_mean``, ``count``, ``n_samples`` with dims
        ``(<params>, eps_A)``; the run coordinates of ``reduce_histories`` (``history``,
        ``n_frames``, ...) on the parameter dims, and ``run_status`` for a
        :func:`run_sweep` result. ``ds.qr_pdf`` is ready for
        ``plot.plot_pdf_grid(ds.qr_pdf, "alpha", "eps_A")`` and ``ds.R_var`` for
        ``plot.plot_variance(ds.R_var, "eps_A", "alpha")``.
    """
    dims, coords, paths, attrs, extra = _paths_by_point(runs, dim, by)
    red = reduce_histories(paths, eps_A, client=client, **reduce_kwargs)
    red = red.drop_vars("run").assign_coords(
        {d: ("run", np.asarray(coords[d]), attrs.get(d, {})) for d in dims})
    if len(dims) == 1:
        red = red.swap_dims(run=dims[0])
    else:
        red = red.set_index(run=dims).unstack("run").transpose(*dims, ...)
    for name, da in extra.items():
        red.coords[f"run_{name}"] = da.astype(str)
    if isinstance(runs, xr.Dataset):
        red.attrs.update({k if k.startswith("sweep_") else f"sweep_{k}": v
                          for k, v in runs.attrs.items()})
    red.attrs["title"] = "Q-R joint PDFs and moments of a parameter sweep (flowstruct sweep)"
    return red


@public
def variance_trend(ds, var="R_var", param="alpha", eps_dim="eps_A"):
    """Does ``var`` fall as ``eps_A`` grows, and as ``param`` grows (Fig. 7's trend)?

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`analyse_sweep` (dims ``(param, eps_A)`` for ``var``).

    Returns
    -------
    xarray.Dataset
        ``var`` itself; ``falls_with_<eps_dim>`` (bool, per ``param``: strictly
        decreasing along ``eps_dim``) and ``falls_with_<param>`` (bool, per ``eps_dim``);
        ``change_with_<eps_dim>`` and ``change_with_<param>``: the relative change from
        the smallest to the largest value of that dim. ``.to_dataframe()`` or
        ``ds[var].to_pandas()`` prints the table.
    """
    da = ds[var].transpose(param, eps_dim).sortby([param, eps_dim])

    def falls(dim):
        return (da.diff(dim) < 0).all(dim)

    def change(dim):
        first, last = da.isel({dim: 0}, drop=True), da.isel({dim: -1}, drop=True)
        return (last - first) / first

    out = xr.Dataset({
        var: da,
        f"falls_with_{eps_dim}": falls(eps_dim),
        f"falls_with_{param}": falls(param),
        f"change_with_{eps_dim}": change(eps_dim),
        f"change_with_{param}": change(param),
    })
    out[f"falls_with_{eps_dim}"].attrs = {
        "long_name": f"{var} strictly decreasing as {eps_dim} grows"}
    out[f"falls_with_{param}"].attrs = {"long_name": f"{var} strictly decreasing as {param} grows"}
    out[f"change_with_{eps_dim}"].attrs = {
        "long_name": f"relative change of {var} from the smallest to the largest {eps_dim}"}
    out[f"change_with_{param}"].attrs = {
        "long_name": f"relative change of {var} from the smallest to the largest {param}"}
    return out


def figure_paths(out_dir, stem="sweep"):
    """The files :func:`sweep_figures` writes: ``{name: path}``."""
    out_dir = Path(out_dir)
    return {"pdf_grid": out_dir / f"{stem}_qr_pdf_grid.png",
            "R_var": out_dir / f"{stem}_R_var.png"}


def sweep_figures(ds, out_dir, param=None, stem="sweep", *, overwrite=True):
    """Fig. 6 (PDF grid, ``param`` by ``eps_A``) and Fig. 7 (``R_var`` against ``eps_A``,
    one line per ``param``) as PNG files (:func:`figure_paths`, each written atomically;
    an existing one replaced only with ``overwrite``); returns ``{name: path}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import eulerian as plot
    from ..plot.style import symbol

    if param is None:
        params = [d for d in ds.R_var.dims if d != "eps_A"]
        if len(params) != 1:
            raise ValueError(f"figures need one sweep parameter besides eps_A, got {params}")
        param = params[0]
    paths = figure_paths(out_dir, stem)
    refuse_overwrite(paths, [], overwrite=overwrite)
    fig = plot.plot_pdf_grid(ds.qr_pdf, param, "eps_A")
    fig.suptitle(f"Fig. 6: Q-R PDFs of the normalised VGT, {symbol(param)} (rows) by "
                 f"{symbol('eps_A')} (columns)")
    save_figure(fig, paths["pdf_grid"], overwrite=overwrite, dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig = plot.plot_variance(ds.R_var, "eps_A", param)
    fig.axes[0].set_title(f"Fig. 7: var($R$) of the normalised VGT against {symbol('eps_A')}")
    save_figure(fig, paths["R_var"], overwrite=overwrite, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return paths
