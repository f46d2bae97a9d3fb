"""Q-R joint PDFs, moments and their figures (flowstruct.eulerian.pdf, flowstruct.plot;
Figs. 4-9)."""

import tracemalloc

import dask
import dask.array as dsa
import matplotlib
import numpy as np
import pytest
import xarray as xr

matplotlib.use("Agg")

import matplotlib.pyplot as plt

import flowstruct
from flowstruct import plot
from flowstruct.eulerian.pdf import (
    AUTO_BIN_COUNTS,
    FINE_BINS,
    Q_RANGE,
    R_RANGE,
    auto_bins,
    delta_zero_curve,
    qr_moments,
    qr_pdf,
)


def _normalised(rng, n):
    A = rng.standard_normal((n, 3, 3))
    return A / np.sqrt((A * A).sum((1, 2)))[:, None, None]


def _inv(q, r, dims=("time", "particle")):
    units = {"units": "1"}
    return xr.Dataset({"Q": (dims, q, units), "R": (dims, r, units)})


def _numpy_qr(A):
    """Q, R of the compressible 3D forms (eqs. 17-19), straight from numpy."""
    P = -np.trace(A, axis1=-2, axis2=-1)
    Q = 0.5 * (P * P - np.einsum("...ij,...ji->...", A, A))
    return Q, -np.linalg.det(A)


@pytest.fixture(scope="module")
def random_inv():
    # Invariants of random normalised tensors (eq. 29), inside the default ranges.
    q, r = _numpy_qr(_normalised(np.random.default_rng(0), 6 * 3000).reshape(6, 3000, 3, 3))
    q[:, ::7] = np.nan  # flagged zero tensors / non-fluid particles
    r[:, ::7] = np.nan
    return _inv(q, r)


def test_default_range_holds_every_normalised_tensor():
    # The bounds derived in flowstruct.eulerian.pdf's docstring: -1/2 <= Q <= 1, |R| <= 3^(-3/2).
    rng = np.random.default_rng(1)
    A = _normalised(rng, 200_000)
    S = rng.standard_normal((1000, 3, 3))
    S = S + S.transpose(0, 2, 1)
    S -= np.trace(S, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3  # Q = -1/2
    S /= np.sqrt((S * S).sum((1, 2)))[:, None, None]
    rot = np.linalg.qr(rng.standard_normal((1000, 3, 3)))[0] / np.sqrt(3)  # |R| = 0.19245
    iso = np.eye(3)[None] / np.sqrt(3)  # Q = 1
    A = np.concatenate([A, S, rot, -rot, iso, -iso])
    Q, R = _numpy_qr(A)
    assert Q.min() >= -0.5 - 1e-12 and Q.max() <= 1.0 + 1e-12
    assert np.abs(R).max() <= 3 ** -1.5 + 1e-12
    assert Q_RANGE == (-0.5, 1.0) and R_RANGE == (-0.2, 0.2)
    pdf = qr_pdf(_inv(Q, R, dims=("particle",)), bins=60, density=False)
    assert int(pdf.sum()) == len(Q) == int(pdf.n_samples)  # nothing dropped


def test_pdf_integrates_to_one_and_equals_histogram2d(random_inv):
    pdf = qr_pdf(random_inv, bins=(40, 30))
    assert pdf.dims == ("time", "Q", "R")
    qe, re = pdf.attrs["Q_edges"], pdf.attrs["R_edges"]
    area = np.outer(np.diff(qe), np.diff(re))
    np.testing.assert_allclose((pdf * area).sum(("Q", "R")), 1.0, rtol=1e-12)
    for t in range(random_inv.sizes["time"]):
        q = random_inv.Q.values[t]
        r = random_inv.R.values[t]
        ok = np.isfinite(q)  # NaN particles excluded
        ref, _, _ = np.histogram2d(q[ok], r[ok], bins=(qe, re), density=True)
        np.testing.assert_allclose(pdf.isel(time=t).values, ref, rtol=1e-12)
    assert int(pdf.n_samples[0]) == np.isfinite(random_inv.Q.values[0]).sum()
    np.testing.assert_allclose(pdf.Q, 0.5 * (qe[1:] + qe[:-1]))
    # Over the run: one PDF, the histogram of all frames together.
    run = qr_pdf(random_inv, bins=(40, 30), dims=("time", "particle"), density=False)
    ok = np.isfinite(random_inv.Q.values)
    ref, _, _ = np.histogram2d(random_inv.Q.values[ok], random_inv.R.values[ok],
                               bins=(qe, re))
    assert run.dims == ("Q", "R")
    np.testing.assert_array_equal(run.values, ref)


def test_explicit_edges_and_range(random_inv):
    qe, re = np.linspace(-0.3, 0.2, 11), np.array([-0.1, -0.02, 0.0, 0.03, 0.1])
    pdf = qr_pdf(random_inv, bins=(qe, re), density=False)
    q, r = random_inv.Q.values[2], random_inv.R.values[2]
    ok = np.isfinite(q)
    ref, _, _ = np.histogram2d(q[ok], r[ok], bins=(qe, re))
    np.testing.assert_array_equal(pdf.isel(time=2).values, ref)
    ranged = qr_pdf(random_inv, bins=8, range=((-0.3, 0.2), (-0.1, 0.1)))
    ref, _, _ = np.histogram2d(q[ok], r[ok], bins=8, range=((-0.3, 0.2), (-0.1, 0.1)),
                               density=True)
    np.testing.assert_allclose(ranged.isel(time=2).values, ref, rtol=1e-12)


def test_dask_equals_in_memory(random_inv):
    eager = qr_pdf(random_inv, bins=25, dims=("time", "particle"))
    lazy = qr_pdf(random_inv.chunk({"time": 1, "particle": 1000}), bins=25,
                  dims=("time", "particle"))
    assert isinstance(lazy.data, dsa.Array)
    np.testing.assert_array_equal(lazy.values, eager.values)
    per_frame = qr_pdf(random_inv.chunk({"time": 2}), bins=25)
    np.testing.assert_array_equal(per_frame.values, qr_pdf(random_inv, bins=25).values)


def test_auto_bins_follow_the_sample_count():
    # The rule 1.3 N^(1/4), clipped to [20, 100], the nearest divisor of FINE_BINS.
    assert [auto_bins(n) for n in (0, 3_600, 144_000, 1_000_000, 10**7, 10**9)] == \
        [20, 20, 25, 40, 75, 100]
    assert all(FINE_BINS % k == 0 for k in AUTO_BIN_COUNTS)
    sizes = [auto_bins(n) for n in np.geomspace(1, 1e9, 200)]
    assert sizes == sorted(sizes)  # more samples, never fewer bins


def test_auto_bins_equal_the_histogram_on_their_edges(random_inv):
    # Counted on the fine grid and merged: exactly the histogram on the merged edges, for
    # numpy and dask data alike; per frame, the fewest samples of a frame set the count.
    for data in (random_inv, random_inv.chunk({"time": 2, "particle": 1000})):
        auto = qr_pdf(data, bins="auto", dims=("time", "particle"), density=False)
        n = int(np.isfinite(random_inv.Q).sum())
        k = auto_bins(n)
        assert auto.shape == (k, k) and "bins_rule" in auto.attrs
        edges = (auto.attrs["Q_edges"], auto.attrs["R_edges"])
        np.testing.assert_allclose(edges[0], np.linspace(*Q_RANGE, k + 1), atol=1e-15)
        ref = qr_pdf(random_inv, bins=edges, dims=("time", "particle"), density=False)
        np.testing.assert_array_equal(auto.values, ref.values)
    per_frame = qr_pdf(random_inv, bins="auto")
    fewest = int(np.isfinite(random_inv.Q).sum("particle").min())
    assert per_frame.sizes["Q"] == auto_bins(fewest)


def test_moments_equal_numpy_nan_reductions(random_inv):
    m = qr_moments(random_inv.chunk({"time": 1}))
    q, r = random_inv.Q.values, random_inv.R.values
    np.testing.assert_allclose(m.Q_mean, np.nanmean(q, axis=1), rtol=1e-12)
    np.testing.assert_allclose(m.Q_var, np.nanvar(q, axis=1), rtol=1e-12)
    np.testing.assert_allclose(m.R_mean, np.nanmean(r, axis=1), rtol=1e-12)
    np.testing.assert_allclose(m.R_var, np.nanvar(r, axis=1), rtol=1e-12)
    np.testing.assert_array_equal(m["count"], np.isfinite(q).sum(axis=1))
    run = qr_moments(random_inv, dims=("time", "particle"))
    np.testing.assert_allclose(run.R_var, np.nanvar(r), rtol=1e-12)


def test_vgt_input_is_normalised_first():
    rng = np.random.default_rng(2)
    A = 5.0 * rng.standard_normal((2, 500, 3, 3))
    A[:, :10] = 0.0  # zero tensors: flagged by normalise_vgt and excluded
    da = xr.DataArray(A, dims=("time", "particle", "i", "j"), attrs={"units": "s-1"})
    pdf = qr_pdf(da, bins=20, density=False)
    Q, R = _numpy_qr(A[:, 10:] / np.sqrt((A[:, 10:] ** 2).sum((2, 3)))[..., None, None])
    ref, _, _ = np.histogram2d(Q[0], R[0], bins=(pdf.attrs["Q_edges"], pdf.attrs["R_edges"]))
    np.testing.assert_array_equal(pdf.isel(time=0).values, ref)
    assert list(pdf.n_samples.values) == [490, 490]
    # Raw (not normalised) invariants need an explicit range.
    with pytest.raises(ValueError, match="range"):
        qr_pdf(flowstruct.invariants(da), bins=10)


def test_delta_zero_curve():
    R, Q = delta_zero_curve(11)
    np.testing.assert_allclose(R, np.linspace(-0.2, 0.2, 11))
    np.testing.assert_allclose(27 * R ** 2 + 4 * Q ** 3, 0.0, atol=1e-15)
    assert (Q <= 0).all()


def test_memory_bounded_reduction():
    # 200 frames x 20,000 particles, Q and R: 64 MB if materialised; built lazily.
    shape, chunks = (200, 20_000), (1, 20_000)
    rs = dsa.random.RandomState(3)
    q = rs.uniform(-0.5, 1.0, size=shape, chunks=chunks)
    r = rs.uniform(-0.2, 0.2, size=shape, chunks=chunks)
    inv = _inv(q, r)
    pdf = qr_pdf(inv, bins=50, dims=("time", "particle"), density=False)
    tracemalloc.start()
    with dask.config.set(scheduler="threads", num_workers=2):
        counts = pdf.values
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert counts.sum() == 200 * 20_000
    # Uniform samples: every bin holds about 4e6 / 2500 = 1600 of them.
    assert abs(counts.mean() - 1600) < 1e-9 and counts.min() > 1300
    size = 2 * q.nbytes
    assert peak < size / 8, (peak, size)


@pytest.fixture(scope="module")
def history_3d(tmp_path_factory):
    import solver

    out = tmp_path_factory.mktemp("pdf") / "db3.nc"
    solver.run(solver.load_scene("dam_break_3d", spacing=0.15, end_time=0.03,
                                 output_interval=0.01), out, progress=False)
    return flowstruct.open_history(out, chunks={"time": 1})


def test_pdf_of_a_history_and_plots(history_3d):
    ds = history_3d
    A = flowstruct.velocity_gradient(ds)
    inv = flowstruct.invariants(flowstruct.normalise_vgt(A))
    lazy = qr_pdf(inv, bins=30)
    eager = qr_pdf(inv.compute(), bins=30)
    np.testing.assert_array_equal(lazy.values, eager.values)
    via_accessor = ds.flowstruct.qr_pdf(bins=30)
    np.testing.assert_array_equal(via_accessor.values, eager.values)
    assert int(eager.n_samples[-1]) == int(inv.Q.isel(time=-1).notnull().sum())

    frame = eager.isel(time=-1)
    fig = plot.plot_qr_pdf(frame, levels=5)
    ax = fig.axes[0]
    contours = [c for c in ax.collections if hasattr(c, "levels")]
    assert len(fig.axes) == 1 and len(contours) == 1
    assert len(contours[0].levels) == 5
    np.testing.assert_allclose(np.diff(np.log10(contours[0].levels)), 0.5)
    assert any(line.get_label() == r"$\Delta = 0$" for line in ax.lines)
    plt.close(fig)

    # Fig. 6: a grid over two parameters (here two frames x two bin counts' stand-ins).
    grid = xr.concat([eager.isel(time=[-2, -1]), eager.isel(time=[-2, -1]) * 0.5],
                     dim=xr.DataArray([0.0, 0.5], dims="eps_A", name="eps_A"))
    fig = plot.plot_pdf_grid(grid, "eps_A", "time", levels=4)
    panels, bar = fig.axes[:4], fig.axes[4:]
    assert len(bar) == 1 and bar[0].get_ylabel() == "joint PDF of (R, Q)"  # one, shared
    assert all(len([c for c in a.collections if hasattr(c, "levels")]) == 1 for a in panels)
    assert [a.get_legend() is not None for a in panels] == [True, False, False, False]
    assert panels[0].get_title().startswith(r"$\epsilon_A$ = 0")  # symbols, not identifiers
    plt.close(fig)

    # Fig. 7: variance of R against one parameter, a line per another.
    var = qr_moments(inv, dims=("time", "particle")).R_var.compute()
    var = xr.concat([var, 2 * var, 3 * var], dim=xr.DataArray([0.1, 0.3, 1.0], dims="alpha"))
    var = xr.concat([var, 0.5 * var], dim=xr.DataArray([0.0, 0.5], dims="eps_A"))
    fig = plot.plot_variance(var, "alpha", "eps_A")
    assert len(fig.axes) == 1 and len(fig.axes[0].lines) == 2
    assert fig.axes[0].get_xlabel() == r"$\alpha$" and fig.axes[0].get_ylabel() == "var($R$)"
    plt.close(fig)

    # Fig. 9: flow classes in a slab of the 3D frame, legend from flag_meanings.
    last = ds.isel(time=-1).compute()
    classes = flowstruct.classify_flow(inv.isel(time=-1)).compute()
    fig = plot.plot_flow_classes(last, classes, axis="y")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    words = {"no valid VGT": "undefined", "walls (no class)": None}
    meanings = classes.attrs["flag_meanings"].split()
    assert labels and all(words.get(lab, lab.replace(" ", "_")) in meanings + [None]
                          for lab in labels)
    assert ax.get_xlabel().startswith("x") and ax.get_ylabel().startswith("z")
    plt.close(fig)


def test_flow_classes_2d_frame():
    # A 2D frame: solid rotation in one half, pure strain in the other.
    n = 200
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 1, (n, 2))
    A = np.zeros((n, 2, 2))
    left = pos[:, 0] < 0.5
    A[left] = [[0.0, -1.0], [1.0, 0.0]]
    A[~left] = [[1.0, 0.0], [0.0, -1.0]]
    A = xr.DataArray(A, dims=("particle", "i", "j"))
    classes = flowstruct.classify_flow(flowstruct.invariants(A))
    frame = xr.Dataset({"position": (("particle", "space"), pos)},
                       coords={"space": ["x", "y"]})
    fig = plot.plot_flow_classes(frame, classes)
    labels = sorted(t.get_text() for t in fig.axes[0].get_legend().get_texts())
    assert labels == ["rotation dominated", "strain dominated"]
    plt.close(fig)
