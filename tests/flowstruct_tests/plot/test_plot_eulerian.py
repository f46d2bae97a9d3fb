"""The Eulerian figures (flowstruct.plot.eulerian: Figs. 4-7 and 9) on hand-made inputs:
isoline levels from the peak, a colour bar numbered at each decade, axis labels with their
units, legends from the data, the slab of a 3D frame, and bad input refused by name.
Drawn with Agg; every figure is inspected through its artists."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

from flowstruct.plot.eulerian import (  # noqa: E402
    CLASS_COLOURS,
    _log_levels,
    plot_flow_classes,
    plot_pdf_grid,
    plot_qr_pdf,
    plot_variance,
)
from solver.core import schema  # noqa: E402

FLAGS = {"flag_values": np.array([0, 1, 2, 3], np.int8),
         "flag_meanings": "undefined neither rotation_dominated strain_dominated"}


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _gaussian_pdf(peak=3.0, n=40, units="1"):
    """A Q-R PDF on [-0.5, 0.5] x [-0.2, 0.2] bins: a Gaussian bump of height ``peak``
    at (R, Q) = (0.05, 0.1), zero where it falls below 1e-4 of the peak."""
    q_edges, r_edges = np.linspace(-0.5, 0.5, n + 1), np.linspace(-0.2, 0.2, n + 1)
    q, r = 0.5 * (q_edges[1:] + q_edges[:-1]), 0.5 * (r_edges[1:] + r_edges[:-1])
    values = peak * np.exp(-((q[:, None] - 0.1) / 0.08) ** 2 - ((r[None] - 0.05) / 0.03) ** 2)
    values[values < 1e-4 * peak] = 0.0
    return xr.DataArray(values, dims=("Q", "R"),
                        coords={"Q": ("Q", q, {"units": units}), "R": ("R", r, {"units": units})},
                        attrs={"Q_edges": q_edges, "R_edges": r_edges})


def _contours(ax):
    return [c for c in ax.collections if hasattr(c, "levels")]


@pytest.mark.parametrize(("peak", "levels", "top"), [(3.0, 7, 0.0), (40.0, 5, 1.5),
                                                     (0.02, 3, -2.0)])
def test_log_levels_are_half_decades_down_from_the_peak(peak, levels, top):
    lv = _log_levels(peak, levels)
    assert len(lv) == levels and lv[-1] <= peak < 10 ** 0.5 * lv[-1]
    np.testing.assert_allclose(np.log10(lv), top - 0.5 * np.arange(levels)[::-1])
    np.testing.assert_array_equal(_log_levels(peak, [0.1, 1.0]), [0.1, 1.0])  # as given


def test_qr_pdf_has_its_levels_numbered_bar_labels_legend_and_fitted_range():
    pdf = _gaussian_pdf()
    fig = plot_qr_pdf(pdf, colorbar=True)
    ax, bar = fig.axes
    (cs,) = _contours(ax)
    np.testing.assert_allclose(cs.levels, 10.0 ** (-0.5 * np.arange(7)[::-1]))
    assert [t.get_text() for t in bar.get_yticklabels()] == [
        "$10^{-3}$", "$10^{-2}$", "$10^{-1}$", "$10^{0}$"]
    assert bar.get_ylabel() == "joint PDF of (R, Q)"
    assert ax.get_xlabel() == "R (normalised, eq. 29)"
    assert ax.get_ylabel() == "Q (normalised, eq. 29)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [r"$\Delta = 0$"]
    # The range: around the bins at or above the lowest isoline, not the empty edges.
    drawn = pdf.values >= 1e-3
    q_in = pdf["Q"].values[drawn.any(axis=1)]
    lo, hi = ax.get_ylim()
    assert lo < q_in.min() and hi > q_in.max() and (lo > -0.5 or hi < 0.5)
    delta = [line for line in ax.lines if line.get_label() == r"$\Delta = 0$"][0]
    R, Q = delta.get_data()
    np.testing.assert_allclose(27 * R ** 2 + 4 * Q ** 3, 0.0, atol=1e-12)


def test_qr_pdf_with_units_on_given_axes_without_curve_or_fit():
    pdf = _gaussian_pdf(units="s-2")
    fig, ax = plt.subplots()
    assert plot_qr_pdf(pdf, ax=ax, levels=[1e-2, 1e-1, 1.0], delta_curve=False,
                       fit_range=False) is fig
    assert ax.get_xlabel() == "R [s-2]" and ax.get_ylabel() == "Q [s-2]"
    np.testing.assert_allclose(_contours(ax)[0].levels, [1e-2, 1e-1, 1.0])
    assert ax.get_legend() is None and ax.get_xlim() == (-0.2, 0.2)
    assert len(fig.axes) == 1  # no colour bar unless asked


def test_an_empty_pdf_draws_no_isoline_and_keeps_its_range():
    fig = plot_qr_pdf(_gaussian_pdf() * 0.0)
    ax = fig.axes[0]
    assert _contours(ax) == [] and ax.get_ylim() == (-0.5, 0.5)


def test_qr_pdf_refuses_other_dims_naming_pdf():
    pdf = _gaussian_pdf().expand_dims(time=[0.0, 1.0])
    with pytest.raises(ValueError, match=r"pdf must have dims \('Q', 'R'\) only.*time"):
        plot_qr_pdf(pdf)


def test_pdf_grid_shares_levels_bar_and_one_legend():
    pdfs = xr.concat([xr.concat([_gaussian_pdf(p) for p in (3.0, 0.3)], dim="time")
                      .assign_coords(time=[0.0, 0.5]) for _ in range(2)],
                     dim=xr.DataArray([0.0, 0.5], dims="eps_A"))
    fig = plot_pdf_grid(pdfs, "eps_A", "time", levels=5)
    panels, bars = fig.axes[:4], fig.axes[4:]
    levels = [tuple(_contours(a)[0].levels) for a in panels]
    assert len(set(levels)) == 1  # the same isolines everywhere: from the peak of all
    np.testing.assert_allclose(levels[0], _log_levels(3.0, 5))
    assert len(bars) == 1 and bars[0].get_ylabel() == "joint PDF of (R, Q)"
    assert [a.get_legend() is not None for a in panels] == [True, False, False, False]
    assert panels[1].get_title() == r"$\epsilon_A$ = 0, $t$ = 0.5"


def test_variance_axes_name_the_parameter_and_moment_with_units():
    var = xr.DataArray([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], dims=("spacing", "eps_A"),
                       coords={"spacing": ("spacing", [0.1, 0.05, 0.025], {"units": "m"}),
                               "eps_A": [0.0, 0.5]}, name="R_var", attrs={"units": "1"})
    ax = plot_variance(var, "spacing", "eps_A").axes[0]
    assert ax.get_xlabel() == r"$\Delta x$ [m]" and ax.get_ylabel() == "var($R$)"
    legend = ax.get_legend()
    assert legend.get_title().get_text() == r"$\epsilon_A$"
    assert [t.get_text() for t in legend.get_texts()] == [r"$\epsilon_A$ = 0",
                                                         r"$\epsilon_A$ = 0.5"]
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), [2.0, 4.0, 6.0])
    np.testing.assert_array_equal(ax.lines[1].get_xdata(), [0.1, 0.05, 0.025])
    other = xr.DataArray([1.0, 2.0], dims="alpha", name="energy",
                         attrs={"long_name": "kinetic energy"})
    ax = plot_variance(other, "alpha").axes[0]
    assert ax.get_ylabel() == "kinetic energy" and ax.get_xlabel() == r"$\alpha$"
    assert ax.get_legend() is None and len(ax.lines) == 1
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [0, 1])  # no coordinate: index


def _frame_2d():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    kind = np.array([0, 0, 0, 0, 0, schema.KIND_BOUNDARY], np.int8)
    frame = xr.Dataset({"position": (("particle", "space"), pos), "kind": ("particle", kind)},
                       coords={"space": ["x", "y"]})
    classes = xr.DataArray(np.array([2, 2, 3, 0, 1, 0], np.int8), dims="particle",
                           attrs=FLAGS)
    return frame, classes


def test_flow_classes_legend_colours_labels_and_walls():
    frame, classes = _frame_2d()
    ax = plot_flow_classes(frame, classes).axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == ["walls (no class)", "no valid VGT", "neither", "rotation dominated",
                     "strain dominated"]
    by_label = {c.get_label(): c for c in ax.collections}
    np.testing.assert_array_equal(by_label["rotation dominated"].get_offsets(),
                                  [[0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(by_label["walls (no class)"].get_offsets(), [[3.0, 3.0]])
    np.testing.assert_allclose(by_label["strain dominated"].get_facecolor()[0],
                               matplotlib.colors.to_rgba(CLASS_COLOURS["strain_dominated"]))


def test_flow_classes_of_a_3d_frame_draw_the_slab_in_the_plane():
    """A 3D column of fluid: with axis="y" the x-z plane, only the particles with
    lo <= y <= hi drawn."""
    g = np.arange(5.0) * 0.1
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    frame = xr.Dataset({"position": (("particle", "space"), pos)},
                       coords={"space": ["x", "y", "z"]})
    classes = xr.DataArray(np.full(len(pos), 2, np.int8), dims="particle", attrs=FLAGS)
    ax = plot_flow_classes(frame, classes, axis="y", slab=(0.15, 0.25)).axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "z [m]"
    (points,) = ax.collections
    assert len(points.get_offsets()) == 25  # the one layer y = 0.2
    # Default slab: the middle tenth, at least 1.5 spacings thick: the middle layer again.
    ax = plot_flow_classes(frame, classes, axis="y").axes[0]
    assert len(ax.collections[0].get_offsets()) == 25


def test_flow_classes_refuse_a_history_naming_ds_frame():
    frame, classes = _frame_2d()
    with pytest.raises(ValueError, match="ds_frame must be one frame"):
        plot_flow_classes(frame.expand_dims(time=[0.0]), classes)
