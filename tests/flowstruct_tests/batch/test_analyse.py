"""flowstruct analyse in one pass (issue 26): each frame's VGT once, the classes file, the
Q-R PDF and its moments fed from it, a progress bar, lean output files."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.gradients import vgt
from flowstruct.batch.analyse import analyse_history
from flowstruct.cli import main
from flowstruct.eulerian.pdf import qr_moments, qr_pdf

FRAMES = 3


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A small 3D history: 9^3 jittered lattice particles, the bottom two layers walls,
    a swirling, stretching flow that changes from frame to frame."""
    dx, m = 0.05, 9
    axis = (np.arange(m) + 0.5) * dx
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(0)
    x = x + rng.uniform(-0.1, 0.1, x.shape) * dx
    kind = np.where(x[:, 2] < 2 * dx, 1, 0).astype(np.int8)
    c = x - 0.5 * m * dx
    velocity = []
    for k in range(FRAMES):
        v = np.stack([-c[:, 1], c[:, 0], 0.3 * (k + 1) * c[:, 2]], -1)
        v = v + 0.1 * dx * rng.standard_normal(x.shape)
        velocity.append(np.where(kind[:, None] == 1, 0.0, v))
    position = np.repeat(x[None], FRAMES, 0)
    density = np.full(position.shape[:2], 1000.0)
    ds = flowstruct.from_arrays(position, np.array(velocity), 1000 * dx ** 3, density,
                                1.3 * dx, time=0.1 * np.arange(FRAMES), kind=kind,
                                spacing=dx, rho0=1000.0)
    out = tmp_path_factory.mktemp("analyse") / "swirl.nc"
    flowstruct.write_history(ds, out)
    return out


@pytest.fixture(scope="module")
def analysed(history, tmp_path_factory):
    """analyse_history's outputs, and how many times the VGT of a frame was computed."""
    calls = []
    original = vgt._frame_vgt

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vgt, "_frame_vgt", counted)
        outputs = analyse_history(history, tmp_path_factory.mktemp("out"), figures=False)
    return outputs, len(calls)


def test_each_frames_vgt_is_computed_once(analysed):
    outputs, calls = analysed
    assert calls == FRAMES
    assert set(outputs) == {"classes", "qr_pdf"}


def _chain_by_hand(history):
    ds = flowstruct.open_history(history, chunks={"time": 1})
    A = flowstruct.normalise_vgt(flowstruct.smooth_vgt(flowstruct.velocity_gradient(ds),
                                                       ds, 0.5))
    inv = flowstruct.invariants(A).compute()
    return ds, inv, flowstruct.classify_flow(inv)


def test_outputs_equal_the_chain_by_hand(history, analysed):
    outputs, _ = analysed
    ds, inv, classes = _chain_by_hand(history)
    fluid = ds.kind.values == 0
    written = xr.load_dataset(outputs["classes"])
    np.testing.assert_array_equal(written.particle.values, ds.particle.values[fluid])
    # Classes are computed in float64 before they are stored: identical.
    np.testing.assert_array_equal(written.flow_class.values, classes.values[:, fluid])
    assert np.isfinite(written.Q.values).sum() > 1000  # a real comparison
    # The invariants are stored as float32: equal to float32 rounding.
    for name in ("P", "Q", "R", "Delta"):
        np.testing.assert_array_equal(written[name].values,
                                      inv[name].values[:, fluid].astype(np.float32))
    pdf = xr.load_dataset(outputs["qr_pdf"])
    edges = (pdf.Q_edges.values, pdf.R_edges.values)
    ref = qr_pdf(inv, bins=edges, dims=("time", "particle"), density=False)
    np.testing.assert_array_equal(pdf.qr_counts.values, ref.values)  # exact counts
    moments = qr_moments(inv, dims=("time", "particle"))
    for name in ("Q_mean", "Q_var", "R_mean", "R_var"):
        # Pairwise (Chan et al.) merging against numpy's two-pass sums: round-off only.
        assert float(pdf[name]) == pytest.approx(float(moments[name]), rel=1e-10)
    assert int(pdf["count"]) == int(moments["count"])


def test_files_are_lean(history, analysed):
    outputs, _ = analysed
    import netCDF4

    with netCDF4.Dataset(outputs["classes"]) as nc:
        for name in ("P", "Q", "R", "Delta", "flow_class"):
            var = nc[name]
            assert var.filters()["zlib"] and var.filters()["shuffle"], name
            assert var.chunking()[0] == 1, name  # by frame
        assert nc["Q"].dtype == np.float32 and nc["flow_class"].dtype == np.int8
        assert nc["time"].units == "s" and "standard_name" not in nc["time"].ncattrs()
    with netCDF4.Dataset(outputs["qr_pdf"]) as nc:
        assert nc["qr_pdf"].filters()["zlib"]
        for name in ("Q", "R", "Q_edges", "R_edges"):
            assert nc[name].units == "1", name
    import os

    assert os.path.getsize(outputs["classes"]) <= os.path.getsize(history)


def test_progress_lines_and_no_progress(history, tmp_path, capsys):
    assert main(["analyse", str(history), "--out-dir", str(tmp_path / "a"),
                 "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert f"analyse: 100% ({FRAMES}/{FRAMES} frame)" in err
    assert main(["analyse", str(history), "--out-dir", str(tmp_path / "b"),
                 "--no-figures", "--no-progress", "--bins", "30"]) == 0
    captured = capsys.readouterr()
    assert "analyse:" not in captured.err
    pdf = xr.load_dataset(tmp_path / "b" / "swirl_qr_pdf.nc")
    assert pdf.sizes["Q"] == 30 and "bins_rule" not in pdf.attrs


def test_bad_bins_are_refused_before_any_work(history, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:  # argparse: not a number
        main(["analyse", str(history), "--out-dir", str(tmp_path), "--bins", "many"])
    assert exit_.value.code == 2
    assert "--bins: expected auto or a whole number, got 'many'" in capsys.readouterr().err
    for bins in (["auto", "30"], ["5000"]):
        assert main(["analyse", str(history), "--out-dir", str(tmp_path), "--bins",
                     *bins]) == 2
        assert "--bins" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_batch_auto_bins_equal_analyse(history, analysed):
    # flowstruct pdf's reduction with bins="auto" over the same samples (every fluid
    # particle of every frame, eps_A = 0.5): the same bins and exactly the same counts.
    from flowstruct.batch.reduce import reduce_histories

    outputs, _ = analysed
    pdf = xr.load_dataset(outputs["qr_pdf"])
    batch = reduce_histories(history, eps_A=0.5, bins="auto", progress=False)
    np.testing.assert_array_equal(batch.Q_edges.values, pdf.Q_edges.values)
    np.testing.assert_array_equal(batch.qr_counts.values[0, 0], pdf.qr_counts.values)
    assert batch.attrs["bins_rule"] == pdf.attrs["bins_rule"]
    assert float(batch.R_var[0, 0]) == pytest.approx(float(pdf.R_var), rel=1e-12)
