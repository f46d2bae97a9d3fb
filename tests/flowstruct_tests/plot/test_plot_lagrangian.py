"""The Lagrangian figures (flowstruct.plot.lagrangian: Figs. 10-15 and FTLE fields) on
hand-made inputs: the paths drawn are the particles' positions, titles and legends say
what and when, axes are labelled with their units, the FTLE colour bar is labelled, and
bad input is refused by name. Drawn with Agg; every figure inspected through its artists."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

import flowstruct  # noqa: E402
from flowstruct.plot.lagrangian import (  # noqa: E402
    GROUP_COLOURS,
    plot_dispersion,
    plot_ftle_field,
    plot_group_invariants,
    plot_trajectories,
)

TIMES = np.array([0.0, 1.0, 2.0])


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def ds():
    """Four particles (ids 10-13) moving in straight lines: x = x0 + t, y = y0 + 2t;
    particle 13 absent (NaN) in frame 0."""
    x0 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    pos = np.stack([x0 + t * np.array([1.0, 2.0]) for t in TIMES])
    pos[0, 3] = np.nan
    return flowstruct.from_arrays(pos, np.ones_like(pos), 1.0, np.ones((3, 4)), 0.5,
                                  time=TIMES, particle=np.arange(10, 14))


def test_trajectories_side_by_side_draw_each_groups_paths(ds):
    fig = plot_trajectories(ds, {"SPH": [10, 11], "tracers": [12, 13]})
    left, right = fig.axes
    assert left.get_title() == "SPH (2 particles)" and right.get_title() == "tracers (2 particles)"
    for a in (left, right):
        assert a.get_xlabel() == "x [m]" and a.get_ylabel() == "y [m]"
    paths = [line for line in left.lines if line.get_linestyle() == "-"]
    np.testing.assert_array_equal(paths[1].get_xdata(), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(paths[1].get_ydata(), [0.0, 2.0, 4.0])
    assert paths[0].get_color() == GROUP_COLOURS[0]
    assert right.lines[0].get_color() == GROUP_COLOURS[1]
    texts = [t.get_text() for t in right.get_legend().get_texts()]
    assert texts == ["tracers, t = 0-2 s", "tracers: start"]
    # The start of particle 13 is its first finite position, frame 1.
    start = [line for line in right.lines if line.get_marker() == "o"][0]
    np.testing.assert_array_equal(start.get_xdata(), [0.0, 2.0])
    np.testing.assert_array_equal(start.get_ydata(), [1.0, 3.0])


def test_trajectories_overlaid_and_on_given_axes(ds):
    fig = plot_trajectories(ds, [10, 11, 12], side_by_side=False, mark_start=False)
    (ax,) = fig.axes
    assert len(ax.lines) == 3 and ax.get_title() == ""
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["particles, t = 0-2 s"]
    fig, axes = plt.subplots(1, 2)
    assert plot_trajectories(ds, {"a": [10], "b": [11]}, ax=axes) is fig
    with pytest.raises(ValueError, match="need 2 axes, got 1"):
        plot_trajectories(ds, {"a": [10], "b": [11]}, ax=axes[0])


def _dispersion(values, units="m2"):
    return xr.DataArray(np.asarray(values, float), dims="time",
                        coords={"elapsed": ("time", TIMES)}, attrs={"units": units})


def test_dispersion_log_axis_units_legend_and_the_ftle_panel():
    D = {"SPH": _dispersion([1e-4, 1e-3, 1e-2]), "mixed": _dispersion([0.0, 1e-5, 1e-4])}
    lam = xr.DataArray([[0.0, 0.0], [0.5, 1.5], [1.0, 2.0]], dims=("time", "pair"),
                       coords={"elapsed": ("time", TIMES)})
    fig = plot_dispersion(D, {"SPH": lam})
    left, right = fig.axes
    assert left.get_yscale() == "log" and left.get_xlabel() == "time since pairing [s]"
    assert left.get_ylabel() == "$D$ [m$^{2}$]"
    assert left.get_legend().get_title().get_text() == "couples"
    assert [t.get_text() for t in left.get_legend().get_texts()] == ["SPH", "mixed"]
    mixed = left.lines[1].get_ydata()
    assert np.isnan(mixed[0]) and mixed[1] == 1e-5  # zero has no place on a log axis
    np.testing.assert_array_equal(right.lines[0].get_ydata(), [0.0, 1.0, 1.5])  # pair mean
    assert right.get_ylabel() == r"$\Lambda$ [s$^{-1}$]"
    one = plot_dispersion(_dispersion([0.0, 1.0, 2.0], units="m"), log=False)
    (ax,) = one.axes
    assert ax.get_yscale() == "linear" and ax.get_ylabel() == "$D$ [m]"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [0.0, 1.0, 2.0])


def test_ftle_scatter_has_its_title_labels_and_colour_bar():
    ftle = xr.DataArray([0.1, np.nan, 0.3, 0.4], dims="particle",
                        attrs={"T": 2.0, "t0": 0.0, "direction": "forward"})
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    fig = plot_ftle_field(ftle, positions, size=10.0)
    ax, bar = fig.axes
    assert ax.get_title() == "forward FTLE from t0 = 0 s, T = 2 s"
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert bar.get_ylabel() == r"FTLE [s$^{-1}$]"
    (points,) = ax.collections
    np.testing.assert_array_equal(points.get_offsets(), positions[[0, 2, 3]])  # NaN left out
    np.testing.assert_array_equal(points.get_array(), [0.1, 0.3, 0.4])


def test_ftle_on_a_grid_and_from_its_history(ds):
    fig = plot_ftle_field(np.arange(6.0), np.column_stack([np.arange(6.0) % 3,
                                                           np.arange(6) // 3]), shape=(2, 3),
                          colorbar=False)
    (ax,) = fig.axes
    (mesh,) = ax.collections
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).ravel(), np.arange(6.0))
    # A ftle_field-like result: its points are its particles' positions at t0 (frame 1).
    ftle = xr.DataArray([1.0, 2.0], dims="particle", coords={"particle": [11, 13]},
                        attrs={"t0": 1.0, "T": 1.0})
    ax = plot_ftle_field(ftle, ds=ds, size=5.0).axes[0]
    np.testing.assert_array_equal(ax.collections[0].get_offsets(), [[2.0, 2.0], [2.0, 3.0]])
    with pytest.raises(ValueError, match="plot_ftle_field: give positions, or ds"):
        plot_ftle_field(ftle)


def test_group_invariants_panels_units_and_band():
    inv = xr.Dataset({"P": ("time", [0.0, 0.0, 0.0]), "P_std": ("time", [0.1, 0.1, 0.1]),
                      "Q": ("time", [1.0, 2.0, 3.0]), "Q_std": ("time", [0.5, 0.5, 0.5])},
                     coords={"time": TIMES})
    inv["Q"].attrs["units"] = "s-2"
    fig = plot_group_invariants({"SPH": inv, "tracers": inv * 2})
    p_ax, q_ax = fig.axes  # P and Q (no R in the Dataset)
    assert q_ax.get_ylabel() == r"$\langle Q \rangle$ [s$^{-2}$]"
    assert p_ax.get_ylabel() == r"$\langle P \rangle$" and q_ax.get_xlabel() == "time [s]"
    np.testing.assert_array_equal(q_ax.lines[1].get_ydata(), [2.0, 4.0, 6.0])
    bands = q_ax.collections
    assert len(bands) == 2  # mean +- 1 s.d. of each group
    np.testing.assert_allclose(bands[0].get_paths()[0].vertices[:, 1].min(), 0.5)
    np.testing.assert_allclose(bands[1].get_paths()[0].vertices[:, 1].max(), 7.0)
    texts = [t.get_text() for t in p_ax.get_legend().get_texts()]
    # The bands' legend entries once, in the first panel's legend.
    assert texts == ["SPH: mean", "SPH: mean $\\pm$ 1 s.d.", "tracers: mean",
                     "tracers: mean $\\pm$ 1 s.d."]
    assert q_ax.get_legend() is None
    fig = plot_group_invariants(inv, names=["Q"], band=False)
    assert len(fig.axes) == 1 and len(fig.axes[0].collections) == 0
