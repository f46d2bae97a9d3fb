"""Batch reductions of histories to Q-R PDFs and moments (flowstruct.batch.reduce,
``flowstruct pdf``).

What is checked, against an independent computation each time:

* the batch PDF integrates to 1 and equals ``np.histogram2d`` of the invariants of the same
  chain computed directly (numpy, in memory), and equals ``qr_pdf`` of the lazy (dask) chain
  on the whole history: the counts are integers, so the comparison is exact;
* moments equal ``np.nanmean`` / ``np.nanvar`` of the same samples to 1e-12 relative (only
  the summation order differs: per-frame partials merged pairwise);
* a distributed worker with a memory limit below the history's size reduces it, and its
  peak memory stays under the limit;
* the command line writes the same numbers, and fails cleanly on bad input.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.batch import reduce as batch
from flowstruct.batch.reduce import reduce_histories
from solver.core.history import HistoryWriter

FLOWSTRUCT = Path(sys.executable).with_name("flowstruct")


def history_attrs(dx, h, **extra):
    """Required global attributes of a synthetic 3D history (data_schema.md)."""
    attrs = {
        "scene": "synthetic", "kernel": "wendland_c2", "dimension": 3, "spacing": dx,
        "smoothing_length": h, "neighbours": 55.0, "rho0": 1000.0, "c_s": 20.0,
        "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False, False), "domain_lower": (0.0, 0.0, 0.0),
        "domain_upper": (1.0, 1.0, 1.0), "precision": "float64", "code_version": "test",
        "scene_toml": "",
    }
    attrs.update(extra)
    return attrs


def write_synthetic_history(path, n_frames, m, seed=0, dtype="float64", compression="zlib",
                            **attrs):
    """``m^3`` jittered-lattice fluid particles in a unit cube carrying an ABC flow whose
    phase changes from frame to frame (a smooth, genuinely 3D velocity gradient)."""
    from solver.core.kernels import smoothing_length

    dx = 1.0 / m
    h = smoothing_length(dx, 55, 3)
    rng = np.random.default_rng(seed)
    axis = (np.arange(m) + 0.5) * dx
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    n = lattice.shape[0]
    k = 2 * np.pi
    with HistoryWriter(path, particle_id=np.arange(n), mass=np.full(n, 1000 * dx ** 3),
                       kind=np.zeros(n, np.int8), dimension=3, compression=compression,
                       attrs=history_attrs(dx, h, precision=dtype, **attrs)) as writer:
        for f in range(n_frames):
            x = lattice + rng.uniform(-0.15, 0.15, lattice.shape) * dx
            a, b, c = 1.0, 0.7 + 0.1 * f, 0.4
            ph = 0.3 * f
            v = np.stack([a * np.sin(k * x[:, 2] + ph) + c * np.cos(k * x[:, 1]),
                          b * np.sin(k * x[:, 0]) + a * np.cos(k * x[:, 2] + ph),
                          c * np.sin(k * x[:, 1]) + b * np.cos(k * x[:, 0])], -1)
            rho = 1000.0 * (1 + 0.01 * rng.standard_normal(n))
            writer.write_frame(0.1 * f, x, v, rho, np.zeros(n))
    return path


@pytest.fixture(scope="module")
def histories(tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    return [write_synthetic_history(d / "a.nc", 3, 14, seed=1, alpha=0.1),
            write_synthetic_history(d / "b.nc", 2, 12, seed=2, alpha=0.3)]


def direct_invariants(path, eps_A):
    """The chain on the whole history, in memory (numpy-backed)."""
    ds = flowstruct.open_history(path)
    A = flowstruct.velocity_gradient(ds)
    if eps_A > 0:
        A = flowstruct.smooth_vgt(A, ds, eps_A)
    return flowstruct.invariants(flowstruct.normalise_vgt(A))


def test_batch_equals_histogram2d_and_nan_moments(histories):
    eps = (0.0, 0.5)
    ds = reduce_histories(histories, eps_A=eps, bins=(30, 20), progress=False)
    assert ds.qr_pdf.dims == ("run", "eps_A", "Q", "R")
    assert list(ds.run.values) == ["a", "b"]
    assert list(ds.n_frames.values) == [3, 2]
    np.testing.assert_allclose(ds.alpha, [0.1, 0.3])
    qe, re = ds.Q_edges.values, ds.R_edges.values
    area = np.outer(np.diff(qe), np.diff(re))
    # Integrates to one (a sum of counts divided by their total: round-off only).
    np.testing.assert_allclose((ds.qr_pdf * area).sum(("Q", "R")), 1.0, rtol=1e-12)
    for r, path in enumerate(histories):
        for e, eps_A in enumerate(eps):
            inv = direct_invariants(path, eps_A)
            q, rr = inv.Q.values.ravel(), inv.R.values.ravel()
            ok = np.isfinite(q) & np.isfinite(rr)
            ref, _, _ = np.histogram2d(q[ok], rr[ok], bins=(qe, re))
            np.testing.assert_array_equal(ds.qr_counts[r, e].values, ref)
            dens, _, _ = np.histogram2d(q[ok], rr[ok], bins=(qe, re), density=True)
            np.testing.assert_allclose(ds.qr_pdf[r, e].values, dens, rtol=1e-12)
            assert int(ds["count"][r, e]) == ok.sum() > 0
            np.testing.assert_allclose(ds.R_var[r, e], np.var(rr[ok]), rtol=1e-12)
            np.testing.assert_allclose(ds.Q_var[r, e], np.var(q[ok]), rtol=1e-12)
            np.testing.assert_allclose(ds.R_mean[r, e], np.mean(rr[ok]), rtol=1e-10,
                                       atol=1e-15)
            np.testing.assert_allclose(ds.Q_mean[r, e], np.mean(q[ok]), rtol=1e-12)


def test_batch_equals_lazy_qr_pdf_and_moments(histories):
    # The dask chain on the whole history (qr_pdf / qr_moments over time and particle).
    path = histories[0]
    ds = flowstruct.open_history(path, chunks={"time": 1})
    A = flowstruct.smooth_vgt(flowstruct.velocity_gradient(ds), ds, 0.25)
    inv = flowstruct.invariants(flowstruct.normalise_vgt(A))
    pdf = flowstruct.qr_pdf(inv, bins=40, dims=("time", "particle"))
    mom = flowstruct.qr_moments(inv, dims=("time", "particle"))
    out = reduce_histories(path, eps_A=0.25, bins=40, progress=False).isel(run=0, eps_A=0)
    np.testing.assert_array_equal(out.qr_pdf.values, pdf.values)
    for v in ("Q_mean", "Q_var", "R_var"):
        np.testing.assert_allclose(out[v], mom[v].values, rtol=1e-12)
    assert int(out["count"]) == int(mom["count"]) == int(out.n_samples)
    ds.close()


def test_frame_selection(histories):
    path = histories[0]
    last = reduce_histories(path, eps_A=0.0, frames=-1, bins=10, progress=False)
    ref = reduce_histories(path, eps_A=0.0, frames=slice(2, None), bins=10, progress=False)
    np.testing.assert_array_equal(last.qr_counts, ref.qr_counts)
    assert float(last.t_start[0]) == pytest.approx(0.2)
    by_time = reduce_histories(path, eps_A=0.0, time_range=(0.05, None), bins=10,
                               progress=False)
    both = reduce_histories(path, eps_A=0.0, frames=[1, 2], bins=10, progress=False)
    # A solver's frame k is at k * interval: 3 * 0.1 = 0.30000000000000004 is "t = 0.3".
    times = np.arange(5) * 0.1
    assert batch._select_frames(times, None, (0.1, 0.3), "f.nc") == [1, 2, 3]
    assert batch._select_frames(times, slice(None, None, 2), (None, 0.3), "f.nc") == [0, 2]
    np.testing.assert_array_equal(by_time.qr_counts, both.qr_counts)
    # Frame counts add up: frames {0} + {1, 2} = all frames.
    first = reduce_histories(path, eps_A=0.0, frames=[0], bins=10, progress=False)
    every = reduce_histories(path, eps_A=0.0, bins=10, progress=True)  # with its tqdm bar
    np.testing.assert_array_equal(first.qr_counts + both.qr_counts, every.qr_counts)
    assert batch.parse_frames("1:3") == slice(1, 3)
    assert batch.parse_frames("0,2") == [0, 2]
    with pytest.raises(ValueError, match="out of range"):
        reduce_histories(path, frames=[7], progress=False)
    with pytest.raises(ValueError, match="no frame selected"):
        reduce_histories(path, time_range=(5.0, 6.0), progress=False)


def test_bad_inputs_name_the_file(tmp_path, histories):
    with pytest.raises(FileNotFoundError, match="missing.nc"):
        reduce_histories([histories[0], tmp_path / "missing.nc"], progress=False)
    junk = tmp_path / "junk.nc"
    junk.write_text("not netCDF")
    with pytest.raises(flowstruct.HistoryFormatError, match="junk.nc"):
        reduce_histories(junk, progress=False)
    with pytest.raises(ValueError, match="eps_A"):
        reduce_histories(histories[0], eps_A=[-0.1], progress=False)


def test_failed_frame_is_named(histories, monkeypatch):
    def broken(*args, **kwargs):
        raise MemoryError("boom")

    monkeypatch.setattr(batch, "_frame_partial_unchecked", broken)
    with pytest.raises(batch.FrameReductionError, match=r"a\.nc, frame 0: MemoryError"):
        reduce_histories(histories[0], frames=[0], progress=False)


def _peak_rss_bytes():
    """This process's peak resident memory: Linux's VmHWM (the high-water mark of its own
    address space; ``ru_maxrss`` is not used: it carries a parent's peak across exec)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


#: Worker memory limit of the bounded-memory tests. distributed pauses a worker at 80% of
#: its limit (and never resumes one whose memory is not its data: imports, numba's code)
#: and kills it at 95%, so the worker's peak must stay under 80%: measured ~330 MB (its
#: imports ~215 MB, numba's compiled code ~70 MB, one frame of 27,000 particles and the
#: VGT chain's temporaries ~45 MB), and 366 MB once in a full local run (numba compiling
#: in the worker): 450 MB (80%: 360 MB) failed then, so 480 MB (384 MB), still below the
#: 526 MB history.
LIMIT = 480e6
#: Particles per side of the big history's lattice.
BIG_SIDE = 31


@pytest.fixture(scope="module")
def big_history(tmp_path_factory):
    # 250 frames x 29,791 particles x 8 per-frame float64 variables (time is one value
    # per frame): 477 MB on disk, uncompressed: the history must be larger than the
    # worker's memory limit.
    path = write_synthetic_history(tmp_path_factory.mktemp("big") / "big.nc", 250, BIG_SIDE,
                                   compression=None)
    assert os.path.getsize(path) > LIMIT * 1.05
    return path


def _limited_reduction(path, **kwargs):
    distributed = pytest.importorskip("distributed")
    if not os.path.exists("/proc/self/status"):
        pytest.skip("peak memory is read from Linux's /proc/self/status")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  memory_limit=LIMIT, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        ds = reduce_histories(path, client=client, progress=False, numba_threads=1, **kwargs)
        peaks = client.run(_peak_rss_bytes)
    return ds, peaks


def test_bounded_memory_on_a_limited_worker(big_history):
    """A worker limited to less memory than the history reduces it within the limit.

    The worker's own peak resident memory (``ru_maxrss``: imports and numba's compiled code
    included) is compared with the limit. A worker that went over 95% of it would be killed
    by its nanny and the reduction would fail (KilledWorker); one over 80% would pause and
    the test would hang. Every 10th frame is reduced, to keep the test short; the slow test
    below reduces them all.
    """
    frames = slice(0, None, 10)
    ds, peaks = _limited_reduction(big_history, eps_A=(0.0, 0.5), frames=frames, bins=20)
    assert len(peaks) == 1  # the one worker, never replaced
    (peak,) = peaks.values()
    assert peak < 0.8 * LIMIT < os.path.getsize(big_history), (peak, LIMIT)
    print(f"worker peak {peak / 1e6:.0f} MB, limit {LIMIT / 1e6:.0f} MB, history "
          f"{os.path.getsize(big_history) / 1e6:.0f} MB")
    assert int(ds.n_frames[0]) == 25
    assert (ds["count"] == 25 * BIG_SIDE ** 3).all()
    ref = reduce_histories(big_history, eps_A=(0.0, 0.5), frames=frames, bins=20,
                           progress=False)
    np.testing.assert_array_equal(ds.qr_counts, ref.qr_counts)
    np.testing.assert_allclose(ds.R_var, ref.R_var, rtol=1e-12)


@pytest.mark.slow
def test_whole_history_on_a_limited_worker(big_history):
    """Every frame of a history larger than the worker's limit, reduced within it."""
    ds, peaks = _limited_reduction(big_history, eps_A=0.0, bins=20)
    (peak,) = peaks.values()
    assert peak < 0.8 * LIMIT, (peak, LIMIT)
    print(f"worker peak {peak / 1e6:.0f} MB, limit {LIMIT / 1e6:.0f} MB, every frame")
    assert int(ds.n_frames[0]) == 250 and int(ds["count"][0, 0]) == 250 * BIG_SIDE ** 3


def _cli(*args):
    cmd = ([str(FLOWSTRUCT)] if FLOWSTRUCT.exists()
           else [sys.executable, "-m", "flowstruct.cli"])
    return subprocess.run([*cmd, *args], check=False, capture_output=True, text=True,
                          timeout=300)


def test_cli_pdf_writes_the_reduction(histories, tmp_path):
    out = tmp_path / "sub" / "pdf.nc"
    res = _cli("pdf", *map(str, histories), "--eps-A", "0", "0.5", "--out", str(out),
               "--bins", "30", "20", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "R_var" in res.stdout and str(out) in res.stdout
    written = xr.open_dataset(out)
    ref = reduce_histories(histories, eps_A=(0.0, 0.5), bins=(30, 20), progress=False)
    np.testing.assert_array_equal(written.qr_counts, ref.qr_counts)
    np.testing.assert_allclose(written.R_var, ref.R_var, rtol=1e-14)
    assert written.qr_pdf.attrs["Q_edges"].size == 31
    assert [p for p in out.parent.iterdir()] == [out]  # no temporary left
    written.close()


def test_cli_pdf_errors(histories, tmp_path):
    out = tmp_path / "pdf.nc"
    res = _cli("pdf", str(histories[0]), str(tmp_path / "nope.nc"), "--out", str(out),
               "--no-progress")
    assert res.returncode == 2 and "nope.nc" in res.stderr
    res = _cli("pdf", str(histories[0]), "--frames", "9", "--out", str(out), "--no-progress")
    assert res.returncode == 2 and "out of range" in res.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []
