"""The figure of tracked structures (flowstruct.plot.structures.plot_structure_tracks) on
hand-made properties and tracks: the steps of each track, the dashed links of a merger,
the points coloured by circulation on a symmetric diverging scale with a labelled colour
bar, a marker and legend entry per event kind at its track's centroid, steps across a
periodic seam left out, the 3D side view. Agg; the Figure's artists are inspected."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

from flowstruct.plot.structures import plot_structure_tracks  # noqa: E402
from flowstruct.structures.tracks import EVENTS  # noqa: E402

NAN = [np.nan, np.nan]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _properties(centroid, values, name="circulation", units="m2 s-1", space=("x", "y"),
                **attrs):
    centroid = np.asarray(centroid, float)
    return xr.Dataset(
        {"centroid": (("time", "structure", "space"), centroid),
         name: (("time", "structure"), np.asarray(values, float), {"units": units})},
        coords={"time": np.arange(centroid.shape[0], dtype=float),
                "structure": np.arange(centroid.shape[1]), "space": list(space)},
        attrs={"kind": "rotation_dominated", **attrs})


def _tracks(track, events=()):
    """``events``: (kind, time, track, members)."""
    members = max([len(e[3]) for e in events], default=1)
    return xr.Dataset({
        "track": (("time", "structure"), np.asarray(track, np.int64)),
        "event_kind": ("event", np.array([EVENTS.index(e[0]) for e in events], np.int8)),
        "event_time": ("event", np.array([e[1] for e in events], float)),
        "event_track": ("event", np.array([e[2] for e in events], np.int64)),
        "event_tracks": (("event", "member"), np.array(
            [list(e[3]) + [-1] * (members - len(e[3])) for e in events],
            np.int64).reshape(len(events), members)),
    })


@pytest.fixture()
def merger():
    """Track 0 moves right along y = 0; track 1 moves left and merges into it at t = 2;
    track 2 is born at t = 3 at (0.5, 0.5). Circulations +-1 and 0.5."""
    centroid = [[[0.0, 0.0], [1.0, 0.0]], [[0.1, 0.0], [0.9, 0.0]],
                [[0.2, 0.0], NAN], [[0.3, 0.0], [0.5, 0.5]]]
    circulation = [[1.0, -1.0], [1.0, -1.0], [2.0, np.nan], [2.0, 0.5]]
    track = [[0, 1], [0, 1], [0, -1], [0, 2]]
    events = [("death", 1.0, 1, [1]), ("merge", 2.0, 0, [0, 1]), ("birth", 3.0, 2, [2])]
    return _properties(centroid, circulation), _tracks(track, events)


def test_tracks_steps_links_colours_events_and_labels(merger):
    properties, tracks = merger
    fig = plot_structure_tracks(properties, tracks)
    ax, bar = fig.axes
    steps = [line for line in ax.lines if line.get_linestyle() == "-"]
    links = [line for line in ax.lines if line.get_linestyle() == "--"]
    # Track 0: three steps, track 1: one; track 2 has a single frame.
    assert len(steps) == 4
    np.testing.assert_array_equal(steps[0].get_xydata(), [[0.0, 0.0], [0.1, 0.0]])
    # The merger: from each predecessor's centroid at t = 1 to the merged one at t = 2.
    ends = sorted(tuple(map(tuple, line.get_xydata())) for line in links)
    assert ends == [((0.1, 0.0), (0.2, 0.0)), ((0.9, 0.0), (0.2, 0.0))]
    points = ax.collections[0]
    assert len(points.get_offsets()) == 7  # every finite centroid
    assert points.get_cmap().name == "RdBu_r"
    assert points.norm.vmin == -2.0 and points.norm.vmax == 2.0  # symmetric about 0
    assert bar.get_ylabel() in ("circulation [m2 s-1]", "circulation [m$^{2}$ s$^{-1}$]")
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == ["birth", "death", "merge"]
    at = {c.get_label(): c.get_offsets() for c in ax.collections[1:]}
    np.testing.assert_array_equal(at["birth"], [[0.5, 0.5]])
    np.testing.assert_array_equal(at["death"], [[0.9, 0.0]])
    np.testing.assert_array_equal(at["merge"], [[0.2, 0.0]])
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_title() == "rotation dominated structure tracks"


def test_positive_values_use_a_sequential_scale_and_given_axes(merger):
    properties, tracks = merger
    properties = properties.assign(volume=(("time", "structure"),
                                           np.abs(properties.circulation.values),
                                           {"units": "m2"}))
    fig, ax = plt.subplots()
    assert plot_structure_tracks(properties, tracks, colour="volume", ax=ax) is fig
    points = ax.collections[0]
    assert points.get_cmap().name == "viridis" and points.norm.vmin == 0.5
    assert fig.axes[1].get_ylabel() in ("volume [m2]", "volume [m$^{2}$]")


def test_a_step_across_the_periodic_seam_is_not_drawn():
    """Period 1 in x: the step 0.9 -> 0.05 is the short way round the seam (0.15), but
    drawn it would cross the whole box; max_jump given draws steps up to it."""
    properties = _properties([[[0.8, 0.5]], [[0.9, 0.5]], [[0.05, 0.5]]], [[1.0]] * 3,
                             period=np.array([1.0, 0.0]))
    tracks = _tracks([[0], [0], [0]])
    ax = plot_structure_tracks(properties, tracks).axes[0]
    steps = [line.get_xydata() for line in ax.lines]
    assert len(steps) == 1
    np.testing.assert_allclose(steps[0], [[0.8, 0.5], [0.9, 0.5]])
    assert ax.get_legend() is None  # no events
    ax = plot_structure_tracks(properties, tracks, max_jump=2.0).axes[0]
    assert len(ax.lines) == 2


def test_3d_takes_the_side_view_and_a_vectors_last_component():
    centroid = [[[0.0, 0.1, 0.0], [2.0, 0.1, 0.5]], [[0.5, 0.1, 0.1], [2.0, 0.1, 0.6]]]
    properties = _properties(centroid, [[1.0, 2.0], [1.0, 2.0]], space=("x", "y", "z"),
                             gravity=np.array([0.0, 0.0, -9.81]))
    vorticity = np.zeros((2, 2, 3))
    vorticity[..., 2] = [[3.0, -4.0], [3.0, -4.0]]
    properties["mean_vorticity"] = (("time", "structure", "space"), vorticity,
                                    {"units": "s-1"})
    ax = plot_structure_tracks(properties, _tracks([[0, 1], [0, 1]]),
                               colour="mean_vorticity").axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "z [m]"
    np.testing.assert_allclose(ax.collections[0].get_array(), [3.0, -4.0, 3.0, -4.0])
    np.testing.assert_array_equal(ax.collections[0].get_offsets()[2], [0.5, 0.1])  # (x, z)
    ax = plot_structure_tracks(properties, _tracks([[0, 1], [0, 1]]), plane=("y", "z"),
                               colour="mean_vorticity").axes[0]
    assert ax.get_xlabel() == "y [m]"


def test_an_unknown_colour_is_refused_by_name(merger):
    properties, tracks = merger
    with pytest.raises(KeyError, match="swirl"):
        plot_structure_tracks(properties, tracks, colour="swirl")
