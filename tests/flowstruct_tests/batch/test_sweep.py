"""Parameter sweeps (flowstruct.batch.sweep, ``flowstruct sweep``): runs over alpha in parallel
through dask.distributed, reduction over eps_A, the Fig. 6/7 Dataset and figures.

Checked against independent computations: the sweep's Dataset equals
:func:`flowstruct.batch.reduce.reduce_histories` of the same files (exact counts; that function
is itself checked against ``np.histogram2d`` in test_batch.py), every history carries the
parameter value it was run with, and the trend helper against hand-made numbers.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import flowstruct
import solver
from flowstruct.batch import sweep
from flowstruct.batch.reduce import reduce_histories

FLOWSTRUCT = Path(sys.executable).with_name("flowstruct")
TINY = ["--set", "spacing=0.1", "--set", "end_time=0.05", "--set", "output_interval=0.025"]


def _cli(*args):
    cmd = ([str(FLOWSTRUCT)] if FLOWSTRUCT.exists()
           else [sys.executable, "-m", "flowstruct.cli"])
    return subprocess.run([*cmd, *args], check=False, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def cli_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    res = _cli("sweep", "dam_break_3d", "--param", "numerics.alpha=0.05,0.3",
               "--eps-A", "0", "0.5", "--out-dir", str(out), "--bins", "30", *TINY,
               "--no-progress")
    assert res.returncode == 0, res.stderr
    return out, res


def test_parse_param_and_dim_names():
    assert sweep.parse_param("numerics.alpha=0.05,0.1,0.3") == ("numerics.alpha",
                                                                [0.05, 0.1, 0.3])
    assert sweep.parse_param("gravity.g=[0,0,-9.81],[0,0,-5]") == (
        "gravity.g", [[0, 0, -9.81], [0, 0, -5]])
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        sweep.parse_param("numerics.alpha")
    assert sweep.dim_names(["numerics.alpha", "fluid.c_s"]) == ["alpha", "c_s"]
    assert sweep.dim_names(["a.x", "b.x", "block.0"]) == ["a_x", "b_x", "block_0"]


def test_cli_sweep_writes_histories_dataset_and_figures(cli_sweep):
    out, res = cli_sweep
    paths = [out / "dam_break_3d_alpha_0.05.nc", out / "dam_break_3d_alpha_0.3.nc"]
    for p, alpha in zip(paths, (0.05, 0.3)):
        ds = flowstruct.open_history(p)
        assert ds.attrs["alpha"] == pytest.approx(alpha)  # the run used its value
        assert ds.attrs["sweep_parameters"] == f"numerics.alpha={alpha}"
        assert ds.sizes["time"] == 3
    for name in ("sweep.nc", "sweep_qr_pdf_grid.png", "sweep_R_var.png"):
        assert (out / name).stat().st_size > 0, name
    assert "R_var" in res.stdout and "alpha=0.05 eps_A=0.5" in res.stdout
    ds = xr.open_dataset(out / "sweep.nc")
    assert ds.qr_pdf.dims == ("alpha", "eps_A", "Q", "R")
    assert ds.R_var.dims == ("alpha", "eps_A")
    np.testing.assert_allclose(ds.alpha, [0.05, 0.3])
    np.testing.assert_allclose(ds.eps_A, [0.0, 0.5])
    assert list(ds.run_status.values) == ["completed", "completed"]
    area = np.outer(np.diff(ds.Q_edges), np.diff(ds.R_edges))
    np.testing.assert_allclose((ds.qr_pdf * area).sum(("Q", "R")), 1.0, rtol=1e-12)
    ref = reduce_histories(paths, eps_A=(0.0, 0.5), bins=30, progress=False)
    np.testing.assert_array_equal(ds.qr_counts.values, ref.qr_counts.values)
    np.testing.assert_allclose(ds.R_var.values, ref.R_var.values, rtol=1e-14)
    ds.close()


def test_analyse_sweep_from_paths_or_mapping(cli_sweep):
    out, _ = cli_sweep
    from_file = xr.open_dataset(out / "sweep.nc")
    paths = sorted(out.glob("dam_break_3d_alpha_*.nc"), reverse=True)  # 0.3 first
    by_attr = sweep.analyse_sweep(paths, eps_A=(0.0, 0.5), bins=30, progress=False)
    np.testing.assert_allclose(by_attr.alpha, [0.05, 0.3])  # sorted by the attribute
    np.testing.assert_array_equal(by_attr.qr_counts, from_file.qr_counts)
    mapping = sweep.analyse_sweep({0.3: paths[0], 0.05: paths[1]}, eps_A=(0.0, 0.5),
                                  bins=30, progress=False)
    np.testing.assert_array_equal(mapping.qr_counts.sel(alpha=[0.05, 0.3]),
                                  from_file.qr_counts)
    trend = sweep.variance_trend(by_attr)
    assert trend.falls_with_eps_A.dims == ("alpha",)
    from_file.close()


def test_variance_trend_on_known_numbers():
    var = xr.DataArray([[4.0, 3.0, 2.0], [3.0, 2.5, 2.4]], dims=("alpha", "eps_A"),
                       coords={"alpha": [0.1, 0.3], "eps_A": [0.0, 0.25, 0.5]})
    t = sweep.variance_trend(xr.Dataset({"R_var": var}))
    assert t.falls_with_eps_A.values.tolist() == [True, True]
    assert t.falls_with_alpha.values.tolist() == [True, True, False]  # 2.4 > 2.0
    np.testing.assert_allclose(t.change_with_eps_A, [-0.5, -0.2])
    np.testing.assert_allclose(t.change_with_alpha, [-0.25, -1 / 6, 0.2])


def test_run_sweep_over_two_parameters(tmp_path):
    runs = sweep.run_sweep("dam_break_3d", {"numerics.alpha": [0.1, 0.3],
                                            "numerics.xsph_eps": [0.0, 0.5]},
                           tmp_path, overrides={"spacing": 0.15, "end_time": 0.02,
                                                "output_interval": 0.01},
                           n_workers=2, progress=False)
    assert runs.history.dims == ("alpha", "xsph_eps")
    assert (runs.status == "completed").all()
    assert runs.alpha.attrs["scene_key"] == "numerics.alpha"
    name = Path(str(runs.history.sel(alpha=0.3, xsph_eps=0.5).values)).name
    assert name == "dam_break_3d_alpha_0.3_xsph_eps_0.5.nc"
    for a in (0.1, 0.3):
        for x in (0.0, 0.5):
            attrs = flowstruct.open_history(str(runs.history.sel(alpha=a, xsph_eps=x).values)
                                            ).attrs
            assert (attrs["alpha"], attrs["xsph_eps"]) == pytest.approx((a, x))
    ds = sweep.analyse_sweep(runs, eps_A=(0.0, 0.5), bins=20, progress=False)
    assert ds.qr_pdf.dims[:3] == ("alpha", "xsph_eps", "eps_A")
    one = reduce_histories(str(runs.history.sel(alpha=0.1, xsph_eps=0.5).values),
                           eps_A=(0.0, 0.5), bins=20, progress=False)
    np.testing.assert_array_equal(ds.qr_counts.sel(alpha=0.1, xsph_eps=0.5),
                                  one.qr_counts.isel(run=0))


def test_bad_sweep_parameters_fail_before_running(tmp_path):
    with pytest.raises(solver.SceneError, match="numerics.alpah"):
        sweep.run_sweep("dam_break_3d", {"numerics.alpah": [0.1]}, tmp_path,
                        progress=False)
    with pytest.raises(solver.SceneError, match="alpha"):
        sweep.run_sweep("dam_break_3d", {"numerics.alpha": [0.1, -1.0]}, tmp_path,
                        progress=False)
    assert list(tmp_path.iterdir()) == []
    res = _cli("sweep", "dam_break_3d", "--param", "numerics.alpha", "--out-dir",
               str(tmp_path / "x"))
    assert res.returncode == 2 and "KEY=V1,V2" in res.stderr
