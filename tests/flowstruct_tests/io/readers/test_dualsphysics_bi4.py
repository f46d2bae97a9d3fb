"""flowstruct.io.readers.dualsphysics_bi4: DualSPHysics' own .bi4 output opened as a Dataset
(flowstruct.open_dualsphysics on a run), its kernel found beside the files, its parts found,
and PartVTK's hand-typed numbers checked against what the files record.

* tests/data/dualsphysics_bi4/data/: two parts of a real DualSPHysics 5.2 run (a 3D
  hydrostatic tank; provenance in its README), checked against bytes decoded here by hand
  with struct and against the hydrostatic pressure the run starts from;
* runs written in tmp_path by tests/data/make_dualsphysics_bi4.py (an independent writer
  of the format): particles leaving the domain, 2D, double positions, pieces of damage.

The tests of opening runs were moved here from test_bi4.py (issue 28: one test file per
module; test_bi4.py keeps the parser's).
"""

import math
import pickle
import struct
import sys
from pathlib import Path
from types import SimpleNamespace

import dask
import numpy as np
import pytest

import flowstruct
from flowstruct import HistoryFormatError
from flowstruct.io import readers
from flowstruct.io.readers import IncompleteOutputError, is_bi4, open_dualsphysics
from flowstruct.io.readers.bi4 import read_bi4_structure
from flowstruct.io.readers.dualsphysics_bi4 import (_kernel_from_run_out, _kernel_from_xml,
                                                    check_given_constants, dsph_kernel,
                                                    find_bi4_parts)

DATA = Path(__file__).resolve().parents[3] / "data"
sys.path.insert(0, str(DATA))
import make_dualsphysics_bi4 as bi4w  # noqa: E402
from test_bi4 import _hand_array, _hand_value  # noqa: E402  (the bytes decoded by hand)

RUN = DATA / "dualsphysics_bi4"
PART0 = RUN / "data" / "Part_0000.bi4"


def test_real_run_opens_with_the_files_numbers_and_the_hydrostatic_start():
    ds = open_dualsphysics(RUN, kernel="Wendland")  # the <case>_out folder above data/
    raw = PART0.read_bytes()
    _, _, _, idp = _hand_array(raw, "Idp", "<u4", 1)
    _, _, _, pos = _hand_array(raw, "Pos", "<f4", 3)
    assert dict(ds.sizes) == {"time": 2, "particle": 15844, "space": 3}
    assert ds.attrs["spacing"] == 0.05 and ds.attrs["smoothing_length"] == _hand_value(
        raw, "H", "d")[1]
    assert ds.attrs["kernel"] == "wendland_c2" and ds.attrs["rho0"] == 1000.0
    np.testing.assert_array_equal(ds.time, [0.0, _hand_value(
        (RUN / "data" / "Part_0001.bi4").read_bytes(), "TimeStep", "d")[1]])
    assert int((ds.kind == 0).sum()) == 5700 and np.all(ds.mass == 0.125)
    first = ds.isel(time=0).load()
    np.testing.assert_array_equal(first.position.values[idp], pos)  # rows are Idp
    # DualSPHysics starts the tank hydrostatic: p = rho0 g (z_top - z), g = 9.81 m/s^2, to
    # the float32 density's rounding (B gamma / rho0 * 6e-5 kg/m^3 ~ 0.2 Pa).
    fluid = first.kind.values == 0
    z = first.position.values[fluid, 2]
    np.testing.assert_allclose(first.pressure.values[fluid], 1000.0 * 9.81 * (z.max() - z),
                               atol=0.5)


def test_the_dataset_is_laid_out_like_the_partvtk_readers():
    bi4 = open_dualsphysics(RUN, kernel="wendland_c2")
    vtk = open_dualsphysics([DATA / "dualsphysics_3d" / "PartFluid_*.vtk",
                             DATA / "dualsphysics_3d" / "PartBound_*.vtk"],
                            kernel="Wendland", spacing=0.1, coefh=0.7, time_out=0.05, rho0=1e3)
    assert set(bi4.data_vars) == set(vtk.data_vars) and set(bi4.dims) == set(vtk.dims)
    for name in vtk.data_vars:
        assert bi4[name].dims == vtk[name].dims and bi4[name].dtype == vtk[name].dtype
        assert bi4[name].attrs.keys() == vtk[name].attrs.keys()
        assert all(np.array_equal(bi4[name].attrs[k], vtk[name].attrs[k])
                   for k in vtk[name].attrs)
    assert set(vtk.attrs) <= set(bi4.attrs)


def test_kernel_is_required_only_where_the_run_does_not_record_it(tmp_path):
    with pytest.raises(ValueError, match=r'do not record the kernel.*kernel="wendland_c2"'):
        open_dualsphysics(RUN)
    case = _case()
    out = tmp_path / "Case_out"
    data = out / "data"
    data.mkdir(parents=True)
    _write_run(data, case, n_parts=1)
    # A GenCase XML as found in the wild: a comment before the declaration and a bare "<"
    # in an attribute (DualSPHysics' parser takes both, ElementTree neither).
    (tmp_path / "Case.xml").write_text(
        '<!-- Case name: x -->\n<?xml version="1.0" encoding="UTF-8" ?>\n<case><casedef>'
        '<p comment="<1 for shear thinning" /></casedef><execution><parameters>'
        '<!-- <parameter key="Kernel" value="2" /> -->'
        '<parameter key="Kernel" value="1" comment="1:Cubic Spline, 2:Wendland" />'
        '</parameters></execution></case>')
    ds = open_dualsphysics(data)
    assert ds.attrs["kernel"] == "cubic_spline" and ds.attrs["kernel_source"].endswith(
        "Case.xml")
    (out / "Run.out").write_text('Viscosity="Artificial"\nKernel="Wendland"\nDp=0.1\n')
    assert open_dualsphysics(data).attrs["kernel"] == "wendland_c2"  # what ran, first


def _case(counts=(6, 2, 2, 10), data2d=False):
    return {"dp": 0.1, "h": 0.17320508, "b": 1.5e5, "gamma": 7.0, "rho0": 1000.0,
            "mass_bound": 1.0, "mass_fluid": 0.9, "counts": counts, "data2d": data2d}


def _write_run(directory, case, n_parts=3, leave=(), posd=False, rng_seed=0):
    """Parts 0..n-1: particle i at (i, 2i, 3i) + part, Vel (part, 0, -i), Rhop 1000 + i;
    the particles in ``leave`` absent from part 1 on; file rows shuffled."""
    rng = np.random.default_rng(rng_seed)
    n = sum(case["counts"])
    bi4w.write_head(directory, case)
    for part in range(n_parts):
        idp = np.array([i for i in range(n) if part == 0 or i not in leave], dtype=np.uint32)
        idp = rng.permutation(idp)
        i = idp.astype(np.float64)
        pos = np.column_stack([i, 2 * i, 3 * i]) + part
        vel = np.column_stack([np.full(idp.size, part), np.zeros(idp.size), -i])
        bi4w.write_part(directory, part, case, time=0.25 * part, idp=idp, pos=pos, vel=vel,
                        rhop=1000.0 + idp, posd=posd)


def test_particles_that_leave_stay_aligned_by_idp_and_turn_nan(tmp_path):
    _write_run(tmp_path, _case(), leave=(7, 15), posd=True)
    ds = open_dualsphysics(tmp_path, kernel="cubic").load()
    np.testing.assert_array_equal(ds.particle, np.arange(20))
    np.testing.assert_array_equal(ds.time, [0.0, 0.25, 0.5])
    # Idp 0-5 fixed, 6-7 moving, 8-9 floating: boundary; 10-19 fluid (Mk blocks in order).
    np.testing.assert_array_equal(ds.kind, [1] * 10 + [0] * 10)
    np.testing.assert_array_equal(ds.mass, [1.0] * 10 + [0.9] * 10)
    i = np.arange(20.0)
    for part in range(3):
        expected = np.column_stack([i, 2 * i, 3 * i]) + part
        if part:
            expected[[7, 15]] = np.nan
        np.testing.assert_array_equal(ds.position.isel(time=part), expected)
    assert np.isnan(ds.density.isel(time=2)[[7, 15]]).all()
    assert ds.density.isel(time=2)[14] == 1014.0
    # Tait's pressure from the files' B, Gamma, RhopZero where no Press is stored.
    assert float(ds.pressure.isel(time=0)[3]) == pytest.approx(1.5e5 * (1.003**7 - 1))


def test_2d_runs_keep_x_and_z(tmp_path):
    _write_run(tmp_path, _case(data2d=True), n_parts=2)
    ds = open_dualsphysics(tmp_path / "Part_*.bi4", kernel="wendland")
    assert ds.attrs["dimension"] == 2 and list(ds.space.values) == ["x", "y"]
    np.testing.assert_array_equal(ds.position.isel(time=1, particle=4), [5.0, 13.0])
    np.testing.assert_array_equal(ds.velocity.isel(time=1, particle=4), [1.0, -4.0])


def test_frames_are_read_lazily_one_task_each_and_the_graph_pickles(tmp_path, monkeypatch):
    _write_run(tmp_path, _case(), n_parts=3)
    calls = []
    original = readers.dualsphysics_bi4._read_bi4_frame_task

    def counting(args):
        calls.append(args[0])
        return original(args)

    monkeypatch.setattr(readers.dualsphysics_bi4, "_read_bi4_frame_task", counting)
    ds = open_dualsphysics(tmp_path, kernel="wendland")
    assert calls == []
    ds.density.isel(time=2).load()
    assert len(calls) == 1 and calls[0][0].endswith("Part_0002.bi4")
    # The first part's ids ride in one shared key, not in every frame's task.
    graph = dict(ds.position.data.__dask_graph__())
    assert sum(str(k).endswith("-layout") for k in graph) == 1
    monkeypatch.setattr(readers.dualsphysics_bi4, "_read_bi4_frame_task", original)
    again = pickle.loads(pickle.dumps(open_dualsphysics(tmp_path, kernel="wendland")))
    with dask.config.set(scheduler="sync"):
        np.testing.assert_array_equal(again.position.values, ds.position.values)


def test_damaged_and_missing_parts_are_reported(tmp_path):
    _write_run(tmp_path, _case(), n_parts=4)
    (tmp_path / "Part_0002.bi4").unlink()
    with pytest.raises(IncompleteOutputError, match=r"part\(s\) \[2\] missing"):
        open_dualsphysics(tmp_path, kernel="wendland")
    last = tmp_path / "Part_0003.bi4"
    last.write_bytes(last.read_bytes()[:-40])
    with pytest.warns(UserWarning, match=r"Part_0003\.bi4: array 'Rhop' runs past the end"):
        ds = open_dualsphysics(tmp_path, kernel="wendland", allow_partial=True)
    np.testing.assert_array_equal(ds.time, [0.0, 0.25])
    (tmp_path / "Part_0000.bi4").write_bytes(b"# vtk DataFile Version 3.0\n" + b"\0" * 80)
    assert not is_bi4(tmp_path / "Part_0000.bi4")
    with pytest.raises(HistoryFormatError, match=r"Part_0000\.bi4: not a DualSPHysics"):
        read_bi4_structure(tmp_path / "Part_0000.bi4")


def test_numbers_for_partvtk_files_are_checked_or_refused(tmp_path):
    _write_run(tmp_path, _case(), n_parts=2)
    ds = open_dualsphysics(tmp_path, kernel="wendland", spacing=0.1,
                           coefh=0.17320508 / math.sqrt(3 * 0.01))
    assert ds.attrs["spacing"] == 0.1
    with pytest.raises(ValueError, match=r"spacing \(Dp\) = 0.2 given, but .* record 0.1"):
        open_dualsphysics(tmp_path, kernel="wendland", spacing=0.2)
    with pytest.raises(ValueError, match="TimeStep"):
        open_dualsphysics(tmp_path, kernel="wendland", time_out=0.25)
    with pytest.raises(ValueError, match="PartVTK files do not record the kernel"):
        open_dualsphysics(DATA / "dualsphysics_3d" / "PartFluid_*.vtk", spacing=0.1, coefh=0.7,
                          time_out=0.05)


def test_open_history_pipeline_runs_on_a_bi4_run(tmp_path):
    """The Dataset feeds the analysis as any history: mass-weighted sums are finite."""
    _write_run(tmp_path, _case(), n_parts=2, leave=(12,))
    ds = flowstruct.open_dualsphysics(tmp_path, kernel="wendland")
    fluid_mass = float(ds.mass.where(ds.kind == 0).sum())
    assert fluid_mass == pytest.approx(9.0)
    assert int(ds.density.isel(time=1).isnull().sum()) == 1


def test_pieces_of_a_part_are_joined_and_side_files_in_a_glob_ignored(tmp_path):
    case = dict(_case(), npiece=2)
    bi4w.write_head(tmp_path, case)
    (tmp_path / "PartOut_000.obi4").write_bytes(b"#FileJBD JPartOutBi4")
    for part in range(2):
        for piece, idp in enumerate((np.arange(0, 12), np.arange(12, 20))):
            i = idp.astype(np.float64)
            bi4w.write_part(tmp_path, part, case, time=0.5 * part, idp=idp.astype(np.uint32),
                            pos=np.column_stack([i, i, i + part]), vel=np.zeros((idp.size, 3)),
                            rhop=np.full(idp.size, 1000.0), piece=piece)
    ds = open_dualsphysics(tmp_path / "*", kernel="wendland")
    assert ds.sizes["particle"] == 20 and list(ds.time.values) == [0.0, 0.5]
    np.testing.assert_array_equal(ds.position.isel(time=1, space=2), np.arange(20.0) + 1)
    (tmp_path / "Part_p01_0001.bi4").unlink()
    with pytest.raises(IncompleteOutputError, match=r"part 1 has 1 of its 2 pieces"):
        open_dualsphysics(tmp_path, kernel="wendland")


def test_parts_of_two_runs_in_one_folder_are_warned_about(tmp_path):
    """A rerun into the same folder leaves parts of both (seen in a public run's data/)."""
    _write_run(tmp_path, dict(_case(), runcode="ja6l4pix"), n_parts=3)
    case = dict(_case(), runcode="jjerr0fe")
    idp = np.arange(20, dtype=np.uint32)
    bi4w.write_part(tmp_path, 3, case, time=0.75, idp=idp, pos=np.zeros((20, 3)),
                    vel=np.zeros((20, 3)), rhop=np.full(20, 1000.0))
    with pytest.warns(UserWarning, match=r"2 different runs \(RunCode ja6l4pix: parts 0-2; "
                                         r"jjerr0fe: parts 3-3\)"):
        open_dualsphysics(tmp_path, kernel="wendland")


# -- the kernel, the parts, the given numbers (the module's helpers) --------------------


def test_the_kernel_names_users_give():
    assert dsph_kernel("Wendland") == dsph_kernel("wendland_c2") == "wendland_c2"
    assert dsph_kernel("CUBIC") == dsph_kernel("cubic_spline") == "cubic_spline"
    with pytest.raises(ValueError, match=r"kernel='quintic': expected one of \['cubic'"):
        dsph_kernel("quintic")


def test_the_kernel_from_run_out_is_the_last_one_logged(tmp_path):
    path = tmp_path / "Run.out"
    path.write_text('Kernel="CubicSpline"\n...\nKernel="Wendland (default)"\n')
    assert _kernel_from_run_out(path) == "wendland_c2"
    path.write_text('Kernel="Gaussian"\nViscosity="Laminar+SPS"\n')
    assert _kernel_from_run_out(path) is None  # not a kernel flowstruct has


def test_the_kernel_from_a_case_xml(tmp_path):
    path = tmp_path / "Case.xml"
    # Parameters without a Kernel entry: DualSPHysics' default, 2 (Wendland).
    path.write_text('<case><execution><parameters><parameter key="Visco" value="0.1"/>'
                    "</parameters></execution></case>")
    assert _kernel_from_xml(path) == "wendland_c2"
    path.write_text("<case><casedef/></case>")
    assert _kernel_from_xml(path) is None  # no execution parameters: not a case XML
    path.write_text('<case><execution><parameters><parameter key="Kernel" value="3"/>'
                    "</parameters></execution></case>")
    with pytest.raises(HistoryFormatError, match=r"Case\.xml: <parameter key=\"Kernel\" "
                                                 r"value='3'/> \(expected 1"):
        _kernel_from_xml(path)


def test_the_parts_of_a_run_are_found_from_its_folders_and_globs(tmp_path):
    data = tmp_path / "Case_out" / "data"
    data.mkdir(parents=True)
    parts = [data / "Part_0000.bi4", data / "Part_p01_0001.bi4", data / "Part_p00_0001.bi4"]
    for path in parts + [data / "Part_Head.ibi4", data / "PartOut_000.obi4"]:
        path.write_bytes(b"")
    expected = sorted(str(p) for p in parts)
    assert find_bi4_parts(data) == expected
    assert find_bi4_parts(data.parent) == expected  # the <case>_out folder above data/
    # DualSPHysics' side files in a glob are not parts ...
    assert find_bi4_parts(str(data / "*")) == expected
    # ... but any other file makes it no .bi4 run, as does a folder without parts.
    (data / "notes.txt").write_text("x")
    assert find_bi4_parts(str(data / "*")) == []
    assert find_bi4_parts(tmp_path) == [] and find_bi4_parts(str(tmp_path / "no*")) == []


def test_numbers_typed_for_partvtk_must_agree_with_the_files():
    ds = SimpleNamespace(attrs={"dimension": 3, "spacing": 0.1, "rho0": 1000.0,
                                "smoothing_length": 0.7 * math.sqrt(3 * 0.01)})
    check_given_constants(ds)  # nothing given: nothing to check
    check_given_constants(ds, spacing=0.1 * (1 + 5e-6), rho0=1000.0, coefh=0.7)
    with pytest.raises(ValueError, match=r"spacing \(Dp\) = 0.2 given, but the .bi4 files "
                                         r"record 0.1; leave it out"):
        check_given_constants(ds, spacing=0.2)
    with pytest.raises(ValueError, match=r"coefh \(H / sqrt\(dimension Dp\^2\)\) = 0.8"):
        check_given_constants(ds, coefh=0.8)
    with pytest.raises(ValueError, match=r"time_out= / times= are for PartVTK files"):
        check_given_constants(ds, times=[0.0, 0.1])
