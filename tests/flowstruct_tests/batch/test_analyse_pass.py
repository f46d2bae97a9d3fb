"""The one pass of ``flowstruct analyse`` (flowstruct.batch.analyse_pass): each frame's
chain, the classes file written as it goes, the Q-R counts and moments summed over the
frames, the figure's frame kept; checked on a tiny 3D history whose normalised invariants
are known: a solid rotation (Q = 1/2, R = 0) in frame 0, a planar pure strain
(Q = -1/2, R = 0) in frame 1."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.batch.analyse_pass import (
    Chain,
    PassResult,
    QRSums,
    _moments,
    frame_invariants,
    one_pass,
)
from flowstruct.eulerian.pdf import auto_bins, qr_moments, qr_pdf

DX, M = 0.1, 5
ROTATION = np.array([[0.0, -2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
STRAIN = np.diag([1.5, -1.5, 0.0])


def _history(kind=None, h=1.3 * DX):
    """5^3 lattice particles in the linear fields ROTATION then STRAIN (eq. 27 is exact
    for them), and 3 walls (kind 1) at rest beyond the kernel's support (2 h) of them."""
    g = (np.arange(M) + 0.5) * DX
    fluid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = np.vstack([fluid, [[1.0, 1.0, 1.0], [1.0, 0.9, 1.0], [0.9, 1.0, 1.0]]])
    n = len(x)
    kind = np.r_[np.zeros(len(fluid)), np.ones(3)].astype(np.int8) if kind is None else kind
    c = x - fluid.mean(axis=0)
    v = np.stack([c @ ROTATION.T, c @ STRAIN.T])
    v[:, len(fluid):] = 0.0
    return flowstruct.from_arrays(np.stack([x, x]), v, 1000 * DX ** 3,
                                  np.full((2, n), 1000.0), h, time=[0.0, 0.5], kind=kind,
                                  particle=np.arange(100, 100 + n))


@pytest.fixture(scope="module")
def ds():
    return _history()


def test_the_chain_defaults_to_automatic_bins():
    chain = Chain(0.5, "corrected")
    assert chain.bins == "auto"
    with pytest.raises(AttributeError):
        chain.eps_A = 0.0  # frozen: every frame computes the same chain


def test_frame_invariants_are_the_chain_by_hand_and_the_known_values(ds):
    chain = Chain(0.5, "corrected")
    frame = ds.isel(time=slice(0, 1)).compute()
    inv = frame_invariants(frame, chain)
    A = flowstruct.smooth_vgt(flowstruct.velocity_gradient(frame), frame, 0.5)
    by_hand = flowstruct.invariants(flowstruct.normalise_vgt(A))
    for name in ("P", "Q", "R", "Delta"):
        np.testing.assert_array_equal(inv[name].values, by_hand[name].values, err_msg=name)
    # No index coordinates (ids, times: no alignment); normalise_vgt's flag stays.
    assert inv["Q"].dims == ("time", "particle") and set(inv.coords) == {"vgt_normalised"}
    fluid = frame["kind"].values == 0
    np.testing.assert_allclose(inv["Q"].values[0, fluid], 0.5, atol=1e-10)
    np.testing.assert_allclose(inv["R"].values[0, fluid], 0.0, atol=1e-10)
    meanings = inv["flow_class"].attrs["flag_meanings"].split()
    rotation = inv["flow_class"].attrs["flag_values"][meanings.index("rotation_dominated")]
    np.testing.assert_array_equal(inv["flow_class"].values[0, fluid], rotation)


def test_qr_sums_over_batches_equal_the_moments_and_pdf_of_all_samples():
    """Two batches with NaNs: the counts are the histogram of the finite samples, the
    moments numpy's mean and (ddof 0) variance of them, and the PDF is qr_pdf's."""
    rng = np.random.default_rng(3)
    q, r = rng.uniform(-0.4, 0.4, (2, 500)), rng.uniform(-0.15, 0.15, (2, 500))
    q[0, :7] = np.nan
    r[1, -3:] = np.nan
    sums = QRSums(30)
    for k in range(2):
        sums.add(q[k], r[k])
    out, pdf = sums.dataset()
    ok = np.isfinite(q) & np.isfinite(r)
    assert int(out["count"]) == ok.sum() == int(out["qr_counts"].sum())
    np.testing.assert_allclose(float(out["Q_mean"]), q[ok].mean(), rtol=1e-12)
    np.testing.assert_allclose(float(out["Q_var"]), q[ok].var(), rtol=1e-12)
    np.testing.assert_allclose(float(out["R_mean"]), r[ok].mean(), rtol=1e-12)
    np.testing.assert_allclose(float(out["R_var"]), r[ok].var(), rtol=1e-12)
    inv = xr.Dataset({"Q": ("particle", q.ravel()), "R": ("particle", r.ravel())})
    np.testing.assert_allclose(pdf.values, qr_pdf(inv, bins=30).values, rtol=1e-12)
    moments = qr_moments(inv)
    np.testing.assert_allclose(float(out["R_var"]), float(moments["R_var"]), rtol=1e-12)
    assert pdf.attrs["reduced_dims"] == "time particle" and "bins_rule" not in pdf.attrs
    np.testing.assert_array_equal(out["Q_edges"].values, sums.bins.q_edges)
    assert out["qr_counts"].attrs["units"] == "1"


def test_automatic_bins_are_coarsened_and_say_their_rule():
    rng = np.random.default_rng(4)
    sums = QRSums("auto")
    sums.add(rng.uniform(-0.4, 0.4, 2000), rng.uniform(-0.15, 0.15, 2000))
    out, pdf = sums.dataset()
    assert "bins_rule" in pdf.attrs and int(out["qr_counts"].sum()) == 2000
    assert out.sizes["Q"] == auto_bins(2000) == out.sizes["R"]


def test_moments_without_a_sample_are_nan_and_count_zero():
    out = _moments(np.zeros(5))
    assert int(out["count"]) == 0
    for name in ("Q_mean", "Q_var", "R_mean", "R_var"):
        assert np.isnan(float(out[name])) and out[name].attrs["units"] == "1"


def test_one_pass_writes_the_classes_file_and_sums_every_frame(ds, tmp_path):
    path = tmp_path / "classes.nc"
    options = {"source": "tiny.nc", "attrs": {"title": "tiny"}, "shown": 1,
               "progress": False}
    result = one_pass(ds, Chain(0.0, "corrected", bins=20), path, options)
    assert isinstance(result, PassResult)
    fluid = ds["kind"].values == 0
    with xr.open_dataset(path) as classes:
        assert set(classes.data_vars) == {"P", "Q", "R", "Delta", "flow_class"}
        np.testing.assert_array_equal(classes["particle"].values, ds["particle"].values[fluid])
        np.testing.assert_array_equal(classes["time"].values, [0.0, 0.5])
        assert classes.attrs["title"] == "tiny" and classes["Q"].dtype == np.float32
        np.testing.assert_allclose(classes["Q"].values, [[0.5] * 125, [-0.5] * 125],
                                   atol=1e-6)
        assert classes["flow_class"].dtype == np.int8
    # The moments over both frames: Q is +1/2 then -1/2, equally often.
    out = result.pdf_dataset
    assert int(out["count"]) == 250
    np.testing.assert_allclose(float(out["Q_mean"]), 0.0, atol=1e-9)
    np.testing.assert_allclose(float(out["Q_var"]), 0.25, rtol=1e-9)
    np.testing.assert_allclose(float(out["R_var"]), 0.0, atol=1e-18)
    # The figure's frame (1, the strain): its classes over every particle, with the ids.
    shown = result.shown_classes
    assert shown.dims == ("particle",)
    np.testing.assert_array_equal(shown["particle"].values, ds["particle"].values)
    meanings = shown.attrs["flag_meanings"].split()
    strain = shown.attrs["flag_values"][meanings.index("strain_dominated")]
    np.testing.assert_array_equal(shown.values[fluid], strain)


def test_a_2d_history_has_no_pdf(tmp_path):
    g = (np.arange(6) + 0.5) * DX
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    ds2 = flowstruct.from_arrays(x, x @ ROTATION[:2, :2].T, 1000 * DX ** 2,
                                 np.full(len(x), 1000.0), 1.3 * DX)
    assert ds2.sizes["time"] == 1
    result = one_pass(ds2, Chain(0.0, "corrected"), tmp_path / "c.nc",
                      {"source": "2d.nc", "attrs": {}, "shown": 0, "progress": False})
    assert result.pdf is None and result.pdf_dataset is None
    with xr.open_dataset(tmp_path / "c.nc") as classes:
        assert "R" not in classes and classes["Q"].sizes["particle"] == 36


@pytest.mark.parametrize("case", ["no fluid", "no neighbours"])
def test_no_usable_data_is_an_error_naming_the_source(tmp_path, case):
    """No fluid particle at all, or fluid without a valid VGT anywhere (a smoothing
    length far below the spacing: no neighbours), is refused naming the history."""
    if case == "no fluid":
        bad = _history(kind=np.ones(M ** 3 + 3, np.int8))
    else:
        bad = _history(h=0.1 * DX)
    with pytest.raises(ValueError, match="tiny.nc: no usable data"):
        one_pass(bad, Chain(0.0, "corrected"), tmp_path / "c.nc",
                 {"source": "tiny.nc", "attrs": {}, "shown": 0, "progress": False})
