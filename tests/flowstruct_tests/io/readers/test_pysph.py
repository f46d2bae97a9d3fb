"""flowstruct.open_pysph (flowstruct.io.readers.pysph) on PySPH's own output files.

Fixtures (tests/data, each with the script that made it, tests/data/make_pysph_fixture.py):
pysph_dam_break_2d/ (HDF5), pysph_dam_break_2d_npz/ (.npz, the same run),
pysph_dam_break_3d/ (gzip HDF5, SPHERIC test 2 with an obstacle), written by PySPH 1.0b2
itself; pysph_kernels.json: PySPH's kernel values; pysph_taylor_green/ (PySPH's periodic
Taylor-Green example, QuinticSpline) and pysph_dam_break_2d_c4/ (the 2D dam break with
--kernel WendlandQuinticC4). Moved here from test_readers.py (issue 28: one test file per
module); the domain= keywords are tested in test_pysph_domain.py.
"""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct import HistoryFormatError
from flowstruct.io import readers
from flowstruct.io.readers import IncompleteOutputError, open_pysph
from solver.core.kernels import KernelConstants

DATA = Path(__file__).resolve().parents[3] / "data"

PYSPH_2D = DATA / "pysph_dam_break_2d"
PYSPH_3D = DATA / "pysph_dam_break_3d"


def copy_dir(src, tmp_path):
    dest = tmp_path / src.name
    shutil.copytree(src, dest)
    return dest


# -- PySPH ------------------------------------------------------------------------------------


def test_pysph_hdf5_matches_the_files():
    ds = open_pysph(str(PYSPH_2D / "*.hdf5")).load()
    files = sorted(PYSPH_2D.glob("*.hdf5"))
    assert ds.sizes == {"time": 3, "particle": 763, "space": 2}
    with h5py.File(files[1]) as f:
        fluid = f["particles/fluid/arrays"]
        n_fluid = fluid["x"].shape[0]
        expected_time = float(f["solver_data"].attrs["t"])
        x, y, u, rho, p = (fluid[k][()] for k in ("x", "y", "u", "rho", "p"))
        n_boundary = f["particles/boundary/arrays/x"].shape[0]
    assert n_fluid == 231 and n_boundary == 532
    assert (ds.kind == 0).sum() == n_fluid and (ds.kind == 1).sum() == n_boundary
    # Fluid first, in file order: exact copies of the stored doubles.
    frame = ds.isel(time=1, particle=slice(0, n_fluid))
    np.testing.assert_array_equal(frame.position.sel(space="x"), x)
    np.testing.assert_array_equal(frame.position.sel(space="y"), y)
    np.testing.assert_array_equal(frame.velocity.sel(space="x"), u)
    np.testing.assert_array_equal(frame.density, rho)
    np.testing.assert_array_equal(frame.pressure, p)
    assert ds.time.values[1] == expected_time
    np.testing.assert_allclose(ds.time, [0.0, 0.1, 0.2], rtol=0, atol=1e-12)
    # Constants: h and the kernel from the files and the log (WendlandQuintic(dim=2)),
    # dx = (m/rho)^(1/2) of the initial lattice = 0.1 m (m = dx^2 rho0 = 10 kg/m).
    assert ds.attrs["kernel"] == "wendland_c2" and ds.attrs["pysph_kernel"] == "WendlandQuintic"
    assert ds.attrs["smoothing_length"] == pytest.approx(0.13, rel=1e-12)
    assert ds.attrs["dimension"] == 2
    assert ds.attrs["spacing"] == pytest.approx(0.1, rel=1e-12)
    np.testing.assert_allclose(ds.mass, 10.0, rtol=1e-15)  # 0.1**2 * 1000 in PySPH
    assert ds.position.attrs["units"] == "m" and ds.kind.attrs["flag_meanings"]


def test_pysph_npz_is_the_same_run_as_hdf5():
    hdf5 = open_pysph(str(PYSPH_2D / "*.hdf5")).load()
    npz = open_pysph(str(DATA / "pysph_dam_break_2d_npz" / "*.npz")).load()
    # Two runs of the same deterministic serial case: identical to the last bit.
    for name in ("position", "velocity", "density", "pressure", "mass", "kind"):
        np.testing.assert_array_equal(npz[name], hdf5[name])
    np.testing.assert_array_equal(npz.time, hdf5.time)


PYSPH_NPZ = DATA / "pysph_dam_break_2d_npz"


class _Payload:
    """Pickles as a call of exec that writes a marker file: what a hostile .npz can do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def _npz_with_payload(tmp_path, marker):
    """A copy of the .npz run whose middle file's solver_data pickles a _Payload."""
    d = copy_dir(PYSPH_NPZ, tmp_path)
    target = d / "dam_break_2d_00187.npz"
    with np.load(target, allow_pickle=True) as data:  # our own fixture: trusted
        members = {name: data[name] for name in data.files}
    solver_data = members["solver_data"].item()
    solver_data["payload"] = _Payload(marker)
    members["solver_data"] = np.array(solver_data, dtype=object)
    np.savez(target, **members)
    return d, target


def test_pysph_npz_is_read_without_unpickling(monkeypatch):
    """By default numpy never unpickles: PySPH's pickled dicts (particle arrays included)
    go through the restricted unpickler, and nothing is lost."""
    real_load = np.load
    modes = []

    def load(*args, **kwargs):
        modes.append(kwargs.get("allow_pickle", False))
        return real_load(*args, **kwargs)

    monkeypatch.setattr(np, "load", load)
    safe = open_pysph(str(PYSPH_NPZ / "*.npz")).load()
    assert modes and not any(modes)
    trusted = open_pysph(str(PYSPH_NPZ / "*.npz"), allow_pickle=True).load()
    assert any(modes)
    xr.testing.assert_identical(safe, trusted)


def test_pysph_npz_needing_full_unpickling_is_refused_unless_allowed(tmp_path):
    marker = tmp_path / "code_ran"
    d, target = _npz_with_payload(tmp_path, marker)
    with pytest.raises(readers.PickleRequiredError) as info:
        open_pysph(str(d / "*.npz"))
    message = str(info.value)
    assert str(target) in message and "builtins.exec" in message
    assert "allow_pickle=True" in message and "trust" in message
    assert isinstance(info.value, HistoryFormatError)
    assert not marker.exists()  # refused before anything was called
    with pytest.raises(readers.PickleRequiredError):  # not a damaged file to skip
        open_pysph(str(d / "*.npz"), allow_partial=True)
    assert not marker.exists()
    ds = open_pysph(str(d / "*.npz"), allow_pickle=True)  # the caller trusts it
    assert marker.exists()  # ... and unpickling did run the file's code
    reference = open_pysph(str(PYSPH_NPZ / "*.npz"))
    np.testing.assert_array_equal(ds.position.values, reference.position.values)


def test_pysph_npz_refused_in_a_frame_read_names_the_file(tmp_path):
    """A particles member that needs unpickling, met only when its frame is computed."""
    marker = tmp_path / "code_ran"
    d = copy_dir(PYSPH_NPZ, tmp_path)
    target = d / "dam_break_2d_00351.npz"
    with np.load(target, allow_pickle=True) as data:
        members = {name: data[name] for name in data.files}
    particles = members["particles"].item()
    particles["fluid"]["arrays"]["extra"] = _Payload(marker)
    members["particles"] = np.array(particles, dtype=object)
    np.savez(target, **members)
    ds = open_pysph(str(d / "*.npz"))  # headers (solver_data) are fine
    with pytest.raises(readers.PickleRequiredError, match="allow_pickle=True"):
        ds.position.isel(time=-1).load()
    assert not marker.exists()


def test_pysph_3d_arrays_and_static_walls():
    ds = open_pysph(str(PYSPH_3D / "*.hdf5"))
    assert ds.attrs["dimension"] == 3 and ds.sizes["space"] == 3
    assert ds.attrs["pysph_arrays"] == "fluid:fluid boundary:boundary obstacle:boundary"
    assert int((ds.kind == 0).sum()) == 540 and int((ds.kind == 1).sum()) == 2747 + 4
    # The wall arrays store no velocity (PySPH's fixed walls): zero, not NaN.
    walls = ds.velocity.where(ds.kind == 1, drop=True).load()
    assert np.all(walls == 0)
    fluid_speed = np.sqrt((ds.velocity.isel(time=-1).where(ds.kind == 0) ** 2).sum("space"))
    assert float(fluid_speed.max()) > 1.0  # the column is collapsing by t = 0.3 s


def test_pysph_gravity_from_the_log_gives_the_figures_side_view():
    """PySPH's log prints the momentum equation with gx, gy, gz (the 3D fixture's script
    sets gz = -9.81, the 2D one gy = -9.81): read as the ``gravity`` attribute, it turns the
    class figure of the 3D dam break to the side view (x-z), as for the solver's runs."""
    from flowstruct.plot.style import view_plane

    ds3 = flowstruct.open_pysph(str(PYSPH_3D / "*.hdf5"))
    np.testing.assert_array_equal(ds3.attrs["gravity"], [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(flowstruct.open_pysph(str(PYSPH_2D / "*.hdf5")).attrs["gravity"],
                                  [0.0, -9.81])
    last = ds3.isel(time=-1)
    fluid = last.position.values[last.kind.values == 0]
    extent = np.ptp(fluid, axis=0)  # the collapsed column: thinnest in z
    assert view_plane(("x", "y", "z"), ds3.attrs["gravity"], extent) == (("x", "z"), "y")
    assert view_plane(("x", "y", "z"), None, extent) == (("x", "y"), "z")  # without: plan


def test_pysph_kernel_mapping_is_exact():
    """Every PySPH kernel class, evaluated by PySPH (pysph_kernels.json, h = 1), equals the
    flowstruct kernel PYSPH_KERNELS maps it to, to 1e-12 of its largest value (round-off;
    tests/solver_tests/test_kernels.py checks the gradients and another h)."""
    table = json.loads((DATA / "pysph_kernels.json").read_text())
    q = np.array(table["q"])
    assert sorted(f"{n}_{d}d" for n in readers.PYSPH_KERNELS for d in (2, 3)) == \
        sorted(table["kernels"])
    for pysph_name, ours in readers.PYSPH_KERNELS.items():
        for dim in (2, 3):
            expected = np.array(table["kernels"][f"{pysph_name}_{dim}d"]["h=1"]["W"])
            values = KernelConstants(ours, 1.0, dim).value(q)
            np.testing.assert_allclose(values, expected, rtol=0,
                                       atol=1e-12 * np.abs(expected).max())


def test_pysph_reads_nothing_until_computed(monkeypatch):
    calls = []
    original = readers.pysph._read_pysph_frame_task

    def counting(args):
        calls.append(args[0])
        return original(args)

    monkeypatch.setattr(readers.pysph, "_read_pysph_frame_task", counting)
    ds = open_pysph(str(PYSPH_3D / "*.hdf5"))
    assert calls == []  # opening read headers and the first file's constants only
    ds.position.isel(time=1).load()
    assert len(calls) == 1 and calls[0][0].endswith("_00153.hdf5")
    ds.load()
    assert len(calls) == 1 + 3


def test_pysph_missing_time_is_reported(tmp_path):
    d = copy_dir(PYSPH_2D, tmp_path)
    (d / "dam_break_2d_00187.hdf5").unlink()
    with pytest.raises(IncompleteOutputError, match=r"dam_break_2d_00187\.hdf5: missing"):
        open_pysph(str(d / "*.hdf5"))
    with pytest.warns(UserWarning, match="00187"):
        ds = open_pysph(str(d / "*.hdf5"), allow_partial=True)
    np.testing.assert_allclose(ds.time, [0.0, 0.2], atol=1e-12)


def test_pysph_missing_time_without_log_from_iteration_counts(tmp_path):
    """Without the log, a gap in regularly spaced iteration counts is still reported."""
    d = tmp_path / "run"
    d.mkdir()
    src = min(PYSPH_2D.glob("*.hdf5"))
    for count in (0, 100, 300, 400, 455):  # 200 is missing; 455 is the final output
        shutil.copy(src, d / f"dam_break_2d_{count:05d}.hdf5")
        with h5py.File(d / f"dam_break_2d_{count:05d}.hdf5", "r+") as f:
            f["solver_data"].attrs["t"] = count * 1e-3
    with pytest.raises(IncompleteOutputError, match="between iterations 100 and 300"):
        open_pysph(str(d / "*.hdf5"), kernel="wendland_c2")


def test_pysph_truncated_file_is_reported(tmp_path):
    d = copy_dir(PYSPH_2D, tmp_path)
    last = d / "dam_break_2d_00351.hdf5"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(IncompleteOutputError, match=r"dam_break_2d_00351\.hdf5: cannot be read"):
        open_pysph(str(d / "*.hdf5"))
    with pytest.warns(UserWarning, match="00351"):
        ds = open_pysph(str(d / "*.hdf5"), allow_partial=True)
    assert ds.sizes["time"] == 2


def test_pysph_refuses_what_it_cannot_read(tmp_path):
    junk = tmp_path / "junk_00010.hdf5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(IncompleteOutputError, match="junk_00010.hdf5"):
        open_pysph(str(junk))
    odd = tmp_path / "results.hdf5"
    odd.write_bytes(b"")
    with pytest.raises(HistoryFormatError, match=r"results\.hdf5: not named like PySPH"):
        open_pysph(str(odd))
    with pytest.raises(FileNotFoundError, match="no PySPH output files match"):
        open_pysph(str(tmp_path / "nothing_*.hdf5"))


def test_pysph_kernel_without_equivalent_or_log(tmp_path):
    d = copy_dir(PYSPH_2D, tmp_path)
    log = d / "dam_break_2d.log"
    log.write_text(log.read_text().replace("WendlandQuintic(dim=2)",
                                           "WendlandQuinticC2_1D(dim=2)"))
    with pytest.raises(ValueError, match="WendlandQuinticC2_1D has no equivalent"):
        open_pysph(str(d / "*.hdf5"))
    ds = open_pysph(str(d / "*.hdf5"), kernel="wendland_c2")  # the user's choice
    assert ds.attrs["kernel"] == "wendland_c2"
    log.unlink()
    with pytest.warns(UserWarning, match="assuming PySPH's default CubicSpline"):
        ds = open_pysph(str(d / "*.hdf5"))
    assert ds.attrs["kernel"] == "cubic_spline"
    assert ds.attrs["dimension"] == 2  # inferred without the log: z = w = 0 everywhere


def test_pysph_unknown_array_names_need_kinds(tmp_path):
    d = copy_dir(PYSPH_2D, tmp_path)
    for path in d.glob("*.hdf5"):
        with h5py.File(path, "r+") as f:
            f.move("particles/boundary", "particles/ghosts")
    with pytest.raises(ValueError, match=r"kind of particle array\(s\) \['ghosts'\]"):
        open_pysph(str(d / "*.hdf5"))
    ds = open_pysph(str(d / "*.hdf5"), kinds={"ghosts": "boundary"})
    assert int((ds.kind == 1).sum()) == 532


def test_pysph_adaptive_h_needs_smoothing_length(tmp_path):
    d = copy_dir(PYSPH_2D, tmp_path)
    first = min(d.glob("*.hdf5"))
    with h5py.File(first, "r+") as f:
        f["particles/fluid/arrays/h"][0] *= 1.1
    with pytest.raises(HistoryFormatError, match="the fluid's h varies"):
        open_pysph(str(d / "*.hdf5"))
    assert open_pysph(str(d / "*.hdf5"), smoothing_length=0.13).attrs["smoothing_length"] == 0.13


# -- PySPH: the periodic Taylor-Green run (QuinticSpline) and WendlandQuinticC4 -------------

PYSPH_TG = DATA / "pysph_taylor_green"
PYSPH_C4 = DATA / "pysph_dam_break_2d_c4"
#: The box of PySPH's taylor_green example (its create_domain()), which its files omit.
TG_DOMAIN = dict(xmin=0, xmax=1, ymin=0, ymax=1, periodic_in_x=True, periodic_in_y=True)


def tg_gradient(x, t, re=100.0):
    """The analytic VGT of PySPH's Taylor-Green field u = -e^bt cos 2pi x sin 2pi y,
    v = e^bt sin 2pi x cos 2pi y (b = -8 pi^2 / Re; pysph.examples.taylor_green)."""
    k, f = 2 * np.pi, np.exp(-8 * np.pi**2 / re * t)
    sx, cx, sy, cy = np.sin(k * x[:, 0]), np.cos(k * x[:, 0]), np.sin(k * x[:, 1]), \
        np.cos(k * x[:, 1])
    a = np.empty((x.shape[0], 2, 2))
    a[:, 0, 0], a[:, 0, 1] = k * f * sx * sy, -k * f * cx * cy
    a[:, 1, 0], a[:, 1, 1] = k * f * cx * cy, -k * f * sx * sy
    return a


def test_pysph_taylor_green_is_periodic_2d_quintic():
    ds = open_pysph(str(PYSPH_TG / "*.hdf5"), domain=TG_DOMAIN)
    with h5py.File(min(PYSPH_TG.glob("*.hdf5"))) as f:
        n_fluid = f["particles/fluid/arrays/x"].shape[0]
        assert np.all(f["particles/fluid/arrays/z"][()] == 0.0)  # PySPH stores z = 0
    assert n_fluid == 400  # nx = 20
    assert ds.attrs["kernel"] == "quintic_spline" and ds.attrs["pysph_kernel"] == "QuinticSpline"
    assert ds.attrs["smoothing_length"] == 0.05  # hdx = 1: h = dx = 1/20
    assert ds.attrs["dimension"] == 2 and ds.sizes["space"] == 2 and "z" not in ds.space
    assert ds.sizes == {"time": 3, "particle": n_fluid, "space": 2}
    np.testing.assert_array_equal(ds.attrs["periodic"], [1, 1])
    np.testing.assert_array_equal(ds.attrs["domain_lower"], [0.0, 0.0])
    np.testing.assert_array_equal(ds.attrs["domain_upper"], [1.0, 1.0])
    # Without domain= nothing is periodic, as before; without the log, z = 0 still gives 2D.
    plain = open_pysph(str(PYSPH_TG / "*.hdf5"))
    assert "periodic" not in plain.attrs and plain.attrs["dimension"] == 2


def test_pysph_taylor_green_density_is_our_kernel_over_the_period():
    """PySPH's TVF scheme stores its summation density rho_a = sum_b m_b W_ab. Summed with
    our quintic_spline, the file's h and the minimum image of the declared period, it is
    PySPH's own to round-off (1e-12) at t = 0.05 and 0.1 s: the kernel, its 3h support, h
    and the periodic box are PySPH's. (The t = 0 file holds the initial rho0 = 1.)"""
    from scipy.spatial import cKDTree

    ds = open_pysph(str(PYSPH_TG / "*.hdf5"), domain=TG_DOMAIN).load()
    k = KernelConstants(ds.attrs["kernel"], ds.attrs["smoothing_length"], 2)
    period = ds.attrs["domain_upper"] - ds.attrs["domain_lower"]
    m = ds.mass.values
    for frame in (1, 2):
        x = np.mod(ds.position.values[frame] - ds.attrs["domain_lower"], period)
        tree = cKDTree(x, boxsize=period)
        pairs = tree.sparse_distance_matrix(tree, k.support, output_type="coo_matrix")
        rho = np.bincount(pairs.row, weights=m[pairs.col] * k.value(pairs.data),
                          minlength=m.size)  # self pairs (r = 0) included
        np.testing.assert_allclose(rho, ds.density.values[frame], rtol=1e-12)


def test_pysph_taylor_green_vgt_against_the_analytic_gradient():
    """The t = 0 frame: PySPH's 20 x 20 lattice with the exact Taylor-Green velocity.

    On a periodic lattice the SPH gradient of each Fourier mode e^(i k.x) is exactly
    i G(k) e^(i k.x) with G(k) = -sum_b V sin(k.x_ab) grad_a W_ab, so eq. 27 is the
    analytic VGT times g/k (g = G_x at k = 2 pi (1, 1), a lattice sum computed here) and
    the corrected VGT that divided by the lattice moment M_xx: both to 1e-12 of max |A|
    (round-off; without domain= the edge particles miss their periodic neighbours and are
    25% off). The analytic gradient itself is met to 5% (g/k = 0.954 at k h = 0.31: the
    quintic spline's smoothing of a 20-dx wavelength)."""
    ds = open_pysph(str(PYSPH_TG / "*.hdf5"), domain=TG_DOMAIN).isel(time=0).load()
    h, dx, kk = ds.attrs["smoothing_length"], 0.05, 2 * np.pi
    k = KernelConstants("quintic_spline", h, 2)
    volume = float((ds.mass / ds.density).values[0])
    offsets = np.arange(-4, 5) * dx
    rx, ry = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))
    r = np.hypot(rx, ry)
    inside = (r > 0) & (r < k.support)
    rx, ry, r = rx[inside], ry[inside], r[inside]
    grad_x = k.gradient_magnitude(r) * rx / r
    g_over_k = -np.sum(volume * np.sin(kk * (rx + ry)) * grad_x) / kk
    moment = -np.sum(volume * rx * grad_x)
    exact = tg_gradient(ds.position.values, 0.0)
    for method, factor in (("sph", g_over_k), ("corrected", g_over_k / moment)):
        vgt = flowstruct.velocity_gradient(ds, method=method).values
        np.testing.assert_allclose(vgt, factor * exact, rtol=0, atol=1e-12 * kk)
        assert np.abs(vgt - exact).max() < 0.05 * kk
    assert 0.95 < g_over_k < 0.96
    cut = flowstruct.velocity_gradient(open_pysph(str(PYSPH_TG / "*.hdf5")).isel(time=0))
    assert np.abs(cut.values - exact).max() > 0.2 * kk


def test_pysph_taylor_green_vgt_does_not_see_where_the_period_is_cut():
    """The last frame (disordered particles): shifting every particle by (0.3, 0.7) m and
    wrapping it into the box leaves each particle's VGT unchanged (to 1e-10 of max |A|)
    when the domain is declared: the period has no seam."""
    ds = open_pysph(str(PYSPH_TG / "*.hdf5"), domain=TG_DOMAIN).isel(time=-1).load()
    vgt = flowstruct.velocity_gradient(ds, method="corrected").values
    moved = ds.copy()
    moved["position"] = (ds.position.dims, np.mod(ds.position.values + [0.3, 0.7], 1.0))
    again = flowstruct.velocity_gradient(moved, method="corrected").values
    np.testing.assert_allclose(again, vgt, rtol=0, atol=1e-10 * np.abs(vgt).max())


def test_pysph_wendland_c4_dam_break():
    ds = open_pysph(str(PYSPH_C4 / "*.hdf5"))
    counts = {}
    with h5py.File(min(PYSPH_C4.glob("*.hdf5"))) as f:
        for name in ("fluid", "boundary"):
            counts[name] = f[f"particles/{name}/arrays/x"].shape[0]
            assert np.all(f[f"particles/{name}/arrays/z"][()] == 0.0)
    assert ds.attrs["kernel"] == "wendland_c4"
    assert ds.attrs["pysph_kernel"] == "WendlandQuinticC4"
    assert ds.attrs["smoothing_length"] == pytest.approx(0.13, rel=1e-12)  # 1.3 dx
    assert ds.attrs["dimension"] == 2 and ds.sizes["space"] == 2
    assert int((ds.kind == 0).sum()) == counts["fluid"] and \
        int((ds.kind == 1).sum()) == counts["boundary"]
    assert "periodic" not in ds.attrs
    # The corrected VGT is exact for a linear field (first-order consistency) wherever its
    # moment matrix is valid, whatever the kernel: here with Wendland C4's sums.
    frame = ds.isel(time=-1).load()
    gradient = np.array([[0.3, -1.2], [0.7, 0.1]])
    frame["velocity"] = (frame.velocity.dims, frame.position.values @ gradient.T)
    values = flowstruct.velocity_gradient(frame, method="corrected").values
    values = values[(frame.kind == 0).values]
    good = np.all(np.isfinite(values), axis=(1, 2))
    assert good.mean() > 0.9
    np.testing.assert_allclose(values[good], np.broadcast_to(gradient, values[good].shape),
                               rtol=0, atol=1e-9)


# -- PySPH: tiny files written here with h5py in pysph.solver.utils.dump's HDF5 layout -------


def _tiny_run(folder, counts=(0, 10), drop=None, gid=False, drop_from=0):
    """Two files ``tiny_NNNNN.hdf5``: a fluid array of 3 particles and a wall of 2 (no
    velocity stored, as PySPH's fixed walls), 2D (z = 0), values known per file;
    ``drop`` = (array, property) left out of the files from number ``drop_from`` on."""
    folder.mkdir(exist_ok=True)
    for k, count in enumerate(counts):
        with h5py.File(folder / f"tiny_{count:05d}.hdf5", "w") as f:
            f.create_group("solver_data").attrs.update({"t": 0.5 * k, "dt": 1e-3, "count": count})
            fluid = {"x": [0.1, 0.2, 0.3 + k], "y": [0.5, 0.5, 0.25], "z": [0.0] * 3,
                     "u": [1.0, -1.0, 0.5 * k], "v": [0.0, 2.0, 3.0], "w": [0.0] * 3,
                     "rho": [1000.0, 1001.0 + k, 999.0], "p": [1.0, 2.0, 3.0 + k],
                     "m": [0.01] * 3, "h": [0.013] * 3}
            if gid:  # a parallel run's global ids: the particles come back in gid order
                fluid["gid"] = np.array([2, 0, 1], dtype=np.uint32)
            wall = {"x": [0.0, 1.0], "y": [0.0, 0.0], "z": [0.0, 0.0], "rho": [1000.0] * 2,
                    "m": [0.02] * 2}
            for name, props in (("fluid", fluid), ("wall", wall)):
                arrays = f.create_group(f"particles/{name}/arrays")
                for prop, values in props.items():
                    if (name, prop) != drop or k < drop_from:
                        arrays[prop] = np.asarray(values)
    return str(folder / "tiny_*.hdf5")


def test_a_tiny_hand_made_run_reads_back_exactly(tmp_path):
    ds = open_pysph(_tiny_run(tmp_path / "run"), kernel="wendland_c2").load()
    assert dict(ds.sizes) == {"time": 2, "particle": 5, "space": 2}
    np.testing.assert_array_equal(ds.time, [0.0, 0.5])
    np.testing.assert_array_equal(ds.kind, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(ds.mass, [0.01, 0.01, 0.01, 0.02, 0.02])
    np.testing.assert_array_equal(ds.position[1], [[0.1, 0.5], [0.2, 0.5], [1.3, 0.25],
                                                   [0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(ds.velocity[1], [[1.0, 0.0], [-1.0, 2.0], [0.5, 3.0],
                                                   [0.0, 0.0], [0.0, 0.0]])  # walls at rest
    np.testing.assert_array_equal(ds.density[1], [1000.0, 1002.0, 999.0, 1000.0, 1000.0])
    np.testing.assert_array_equal(ds.pressure[1, :3], [1.0, 2.0, 4.0])
    assert np.isnan(ds.pressure[1, 3:]).all()  # no p stored for the wall
    assert ds.attrs["smoothing_length"] == 0.013 and ds.attrs["dimension"] == 2
    assert ds.attrs["pysph_arrays"] == "fluid:fluid wall:boundary"
    assert ds.attrs["spacing"] == pytest.approx(np.median(0.01 / np.array(
        [1000.0, 1001.0, 999.0])) ** 0.5, rel=1e-12)


def test_global_ids_order_the_particles(tmp_path):
    ds = open_pysph(_tiny_run(tmp_path / "run", gid=True), kernel="wendland_c2")
    np.testing.assert_array_equal(ds.position.values[0, :3, 0], [0.2, 0.3, 0.1])


@pytest.mark.parametrize(("drop", "message"), [
    # Checked before the spacing is estimated from it (once a bare KeyError).
    pytest.param(("fluid", "rho"), r"tiny_00000\.hdf5: array 'fluid' has no density 'rho'",
                 id="rho-in-the-first-file"),
    pytest.param(("wall", "rho"), r"tiny_00000\.hdf5: array 'wall' has no density 'rho'",
                 id="rho-of-the-walls"),
    pytest.param(("wall", "m"), r"tiny_00000\.hdf5: array 'wall' has no mass 'm'", id="m"),
    pytest.param(("fluid", "v"), r"tiny_00000\.hdf5: fluid array 'fluid' has no stored "
                 "velocity", id="v"),
    pytest.param(("fluid", "h"), r"tiny_00000\.hdf5: no smoothing length 'h' stored", id="h"),
])
def test_a_missing_property_is_named_with_its_file_and_array(tmp_path, drop, message):
    pattern = _tiny_run(tmp_path / "run", drop=drop)
    with pytest.raises(HistoryFormatError, match=message):
        open_pysph(pattern, kernel="wendland_c2").load()


def test_files_of_several_runs_or_formats_are_refused(tmp_path):
    _tiny_run(tmp_path / "run")
    (tmp_path / "run" / "other_00020.hdf5").write_bytes(
        (tmp_path / "run" / "tiny_00010.hdf5").read_bytes())
    with pytest.raises(HistoryFormatError, match=r"files of several runs \(\['other', 'tiny'\]\)"):
        open_pysph(str(tmp_path / "run" / "*.hdf5"), kernel="wendland_c2")
    (tmp_path / "run" / "tiny_00030.npz").write_bytes(b"")
    with pytest.raises(HistoryFormatError, match=r"mixed \.hdf5 and \.npz files"):
        open_pysph(str(tmp_path / "run" / "tiny_*"), kernel="wendland_c2")


def test_a_property_missing_from_a_later_file_is_named_when_its_frame_is_read(tmp_path):
    ds = open_pysph(_tiny_run(tmp_path / "run", drop=("fluid", "rho"), drop_from=1),
                    kernel="wendland_c2")
    np.testing.assert_array_equal(ds.density[0, :3], [1000.0, 1001.0, 999.0])
    with pytest.raises(HistoryFormatError,
                       match=r"tiny_00010\.hdf5: array 'fluid' has no density 'rho'"):
        ds.density[1].load()
