"""Structure properties and tracks (flowstruct.structure_properties, track_structures)."""

import numpy as np
import pytest
from _structure_flows import (
    lamb_oseen_circulation,
    lamb_oseen_velocity,
    taylor_green,
    vortex_frames,
)

import flowstruct
from flowstruct.structures.tracks import events_table, overlap_links


def test_lamb_oseen_circulation_within_two_percent():
    """One Lamb-Oseen vortex (core 0.2, circulation 1) on disordered particles (a lattice
    jittered by up to 0.4 spacings): the structure's circulation, sum omega m/rho, matches
    the exact circulation inside the circle of the same area, 1 - exp(-r^2/rc^2), within
    2% (measured 0.9%). The region is a disk to within the particles' disorder, and both
    sides integrate the same radial vorticity, so the difference is the VGT's and the
    quadrature's error."""
    ds = vortex_frames([[(0.0, 0.0)]], n=80)
    labels = flowstruct.label_structures(ds)
    props = flowstruct.structure_properties(ds, labels).isel(time=0, structure=0)
    radius = np.sqrt(float(props.volume) / np.pi)
    exact = lamb_oseen_circulation(radius, 1.0, 0.2)
    assert float(props.circulation) == pytest.approx(exact, rel=0.02)
    assert np.abs(props.centroid.values).max() < ds.attrs["smoothing_length"]
    # A disk: equal axes to within the disorder, semi-axes ~ the equivalent radius.
    np.testing.assert_allclose(props.axis_length.values, radius, rtol=0.05)
    for name, var in props.data_vars.items():
        assert "units" in var.attrs and "long_name" in var.attrs, name


def test_taylor_green_four_tracks_without_events():
    ds = taylor_green(n=40, frames=4)
    labels = flowstruct.label_structures(ds)
    tracks = flowstruct.track_structures(ds, labels)
    track = tracks.track.values
    assert track.shape == (4, 4)
    for t in range(4):
        assert sorted(track[t]) == [0, 1, 2, 3]
    assert tracks.sizes["event"] == 0
    np.testing.assert_array_equal(tracks.track_start.values, 0.0)
    np.testing.assert_allclose(tracks.track_end.values, ds.time.values[-1])


# Two co-rotating vortices approaching each other on fixed particles: two structures
# while apart, one once their rotation dominated regions touch.
SEPARATIONS = [0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1]


@pytest.fixture(scope="module")
def merging():
    ds = vortex_frames([[(-d / 2, 0.0), (d / 2, 0.0)] for d in SEPARATIONS], n=60)
    return ds, flowstruct.label_structures(ds).compute()


def test_co_rotating_vortices_merge_once(merging):
    ds, labels = merging
    tracks = flowstruct.track_structures(ds, labels)
    counts = (labels.max("particle") + 1).values
    assert counts[0] == 2 and counts[-1] == 1 and (np.diff(counts) <= 0).all()
    events = events_table(tracks)
    assert [e["kind"] for e in events] == ["merge"]
    merge = events[0]
    first_single = int(np.argmax(counts == 1))
    assert merge["time"] == ds.time.values[first_single]
    assert merge["tracks"] == [0, 1] and merge["track"] in (0, 1)


def test_reversed_in_time_the_merger_is_a_split(merging):
    ds, labels = merging
    backwards = labels.isel(time=slice(None, None, -1))
    events = events_table(flowstruct.track_structures(ds, backwards))
    assert [e["kind"] for e in events] == ["split"]


def test_overlap_rule():
    before = np.array([0, 0, 0, 0, 1, 1, -1, -1])
    after = np.array([0, 0, 0, -1, 0, -1, 1, 1])
    a, b, shared = overlap_links(before, after, 0.5)
    # 0 -> 0: 3 shared of min(4, 4); 1 -> 0: 1 of min(2, 4) = 0.5; new structure 1: none.
    assert list(zip(a, b, shared)) == [(0, 0, 3), (1, 0, 1)]
    a, _, _ = overlap_links(before, after, 0.6)
    assert list(a) == [0]


def test_birth_and_death():
    labels = np.array([[0, 0, 0, -1, -1, -1], [0, 0, 0, 1, 1, 1], [-1, -1, -1, 0, 0, 0]])
    import xarray as xr

    da = xr.DataArray(labels, dims=("time", "particle"), coords={"time": [0.0, 1.0, 2.0]})
    events = events_table(flowstruct.track_structures(None, da))
    assert [(e["kind"], e["time"], e["track"]) for e in events] == [
        ("birth", 1.0, 1), ("death", 1.0, 0)]


def test_write_structures(tmp_path, merging):
    import xarray as xr

    ds, _ = merging
    paths = flowstruct.write_structures(ds, tmp_path / "s.nc")
    out = xr.open_dataset(paths["structures"])
    assert out.attrs["Conventions"] == "CF-1.11"
    assert {"structure_label", "circulation", "track", "event_kind"} <= set(out.variables)
    assert int(out.event_kind.size) == 1
    assert (tmp_path / "s.png").stat().st_size > 0


def test_3d_vortex_tube_axis_and_core():
    """A Lamb-Oseen tube along z, periodic in z: one structure through the period, its mean
    vorticity along +z (the exact direction; tolerance 1e-3 rad for the disorder's
    asymmetry), its longest principal axis along z, and its LAVD core (3D lavd_eddies) on
    the tube's axis within h."""
    rng = np.random.default_rng(4)
    n, nz, w = 30, 12, 0.6
    dx = 2 * w / n
    g = -w + (np.arange(n) + 0.5) * dx
    gz = (np.arange(nz) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, gz, indexing="ij"), -1).reshape(-1, 3)
    x += rng.uniform(-0.2, 0.2, x.shape) * dx
    v = np.zeros_like(x)
    v[:, :2] = lamb_oseen_velocity(x[:, :2], (0.0, 0.0), 1.0, 0.2)
    ds = flowstruct.from_arrays(
        np.stack([x, x]), np.stack([v, v]), 1000 * dx ** 3, np.full((2, len(x)), 1000.0),
        1.3 * dx, time=[0.0, 1.0], periodic=np.array([0, 0, 1]),
        domain_lower=np.array([-w, -w, 0.0]), domain_upper=np.array([w, w, nz * dx]))
    labels = flowstruct.label_structures(ds)
    props = flowstruct.structure_properties(ds, labels).isel(time=0, structure=0)
    assert int(labels.isel(time=0).max()) == 0
    np.testing.assert_allclose(props.vorticity_axis.values, [0, 0, 1], atol=1e-3)
    assert abs(props.principal_axes.values[0, 2]) > 0.99
    cores = flowstruct.lavd_eddies(ds, flowstruct.lavd(ds, 0.0, 1.0))
    assert np.hypot(*cores.centre.values[0, :2]) < ds.attrs["smoothing_length"]


def test_particle_tracks(merging):
    from flowstruct.structures.tracks import particle_tracks

    ds, labels = merging
    tracks = flowstruct.track_structures(ds, labels)
    per_particle = particle_tracks(labels, tracks).values
    for t in (0, len(SEPARATIONS) - 1):
        lab = labels.values[t]
        np.testing.assert_array_equal(per_particle[t][lab < 0], -1)
        np.testing.assert_array_equal(per_particle[t][lab >= 0],
                                      tracks.track.values[t][lab[lab >= 0]])
    lazy = particle_tracks(labels.chunk({"time": 1}), tracks)
    np.testing.assert_array_equal(lazy.compute().values, per_particle)


def test_structures_file_passes_cf_checker(tmp_path, merging):
    """compliance-checker cf:1.11 finds no error in write_structures' file but one that is
    chosen (its one warning, the recommended order of dims, would put structure before
    time): the frame coordinate ``time`` is a duration in s, so that plain xarray reads
    seconds, not 1970 dates, and the checker's §5.1 wants a coordinate variable named time
    to be a reference time (data_schema.md, "Time")."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    checker = Path(sys.executable).parent / "compliance-checker"
    if not checker.exists():
        pytest.skip("compliance-checker is not installed")
    ds, _ = merging
    path = flowstruct.write_structures(ds, tmp_path / "s.nc", figure=False)["structures"]
    report = tmp_path / "cf.json"
    # Its exit status reflects the warnings too: the report is what is checked.
    subprocess.run([str(checker), "-t", "cf:1.11", "-f", "json_new", "-o", str(report),
                    path], capture_output=True, text=True, check=False)
    (entry,) = json.loads(report.read_text()).values()
    errors = [(c["name"], c["msgs"]) for c in entry["cf:1.11"].get("high_priorities", [])
              if c["value"][0] < c["value"][1] or c["msgs"]]
    chosen = "Coordinate variable 'time' should have standard_name='time'"
    errors = [(name, [m for m in msgs if not m.startswith(chosen)]) for name, msgs in errors]
    assert [(name, msgs) for name, msgs in errors if msgs] == []
