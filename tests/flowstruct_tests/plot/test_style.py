"""The figure style (flowstruct.plot.style) and the figures that use it: the side view
chosen from gravity, colour bars numbered at each decade, ranges fitted to the data, a
legend for the Delta = 0 curve, fluid-only flow classes."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import xarray as xr  # noqa: E402

import flowstruct  # noqa: E402
from flowstruct import plot  # noqa: E402
from flowstruct.plot.style import fitted_limits, view_plane  # noqa: E402
from solver.core import schema  # noqa: E402


@pytest.mark.parametrize(("gravity", "extent", "drawn", "normal"), [
    ((0, 0, -9.81), (3.2, 1.0, 2.0), ("x", "z"), "y"),   # a 3D dam break: the side view
    ((0, 0, -9.81), (1.0, 3.2, 2.0), ("y", "z"), "x"),   # the same tank turned
    ((0, -9.81, 0), (3.2, 2.0, 1.0), ("x", "y"), "z"),   # y up
    (None, (1.0, 1.0, 0.1), ("x", "y"), "z"),            # no gravity: the thin axis
])
def test_view_plane_holds_the_vertical_and_the_longest_horizontal(gravity, extent, drawn,
                                                                  normal):
    assert view_plane(("x", "y", "z"), gravity, extent) == (drawn, normal)


def test_fitted_limits_leave_a_margin_around_the_filled_bins():
    edges = np.linspace(-0.5, 1.0, 16)  # bins of 0.1
    values = np.zeros((15, 4))
    values[0:5] = 1.0  # Q from -0.5 (the lowest edge) to 0.0
    lo, hi = fitted_limits(values, edges, 0)
    assert lo < -0.5 and hi > 0.0  # nothing on the frame
    assert hi < 0.5  # the empty top of the range is not drawn


def _strain_and_rotation_pdf(n=20000, seed=2):
    """Normalised invariants of random tensors: a PDF that fills part of the range."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, 3, 3))
    A -= np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3
    inv = flowstruct.invariants(flowstruct.normalise_vgt(xr.DataArray(
        A, dims=("particle", "i", "j"))))
    return flowstruct.qr_pdf(inv, bins=40)


def test_qr_pdf_figure_is_numbered_labelled_and_fitted():
    pdf = _strain_and_rotation_pdf()
    fig = plot.plot_qr_pdf(pdf, colorbar=True)
    ax, bar = fig.axes
    labels = [t.get_text() for t in bar.get_yticklabels()]
    assert len(labels) >= 2 and all(lab.startswith("$10^{") for lab in labels)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [r"$\Delta = 0$"]
    q = pdf["Q"].values[np.asarray(pdf.values > 0).any(axis=1)]
    lo, hi = ax.get_ylim()
    assert lo < q.min() and hi > q.max()          # the data inside the frame
    assert hi < float(pdf.attrs["Q_edges"][-1])   # not the fixed range's empty top
    assert "normalised" in ax.get_xlabel() and "normalised" in ax.get_ylabel()
    plt.close(fig)


def _dam_break_frame():
    """A 3D frame: fluid in a block, a floor of walls, gravity along -z."""
    g = np.arange(0.0, 1.0, 0.1)
    x, y, z = np.meshgrid(g * 2, g, g, indexing="ij")
    fluid = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    fx, fy = np.meshgrid(np.arange(0.0, 3.0, 0.1), g, indexing="ij")
    floor = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, -0.1)])
    pos = np.vstack([fluid, floor])
    kind = np.r_[np.full(len(fluid), schema.KIND_FLUID), np.full(len(floor),
                                                                 schema.KIND_BOUNDARY)]
    frame = xr.Dataset({"position": (("particle", "space"), pos),
                        "kind": ("particle", kind.astype(np.int8))},
                       coords={"space": ["x", "y", "z"]}, attrs={"gravity": [0, 0, -9.81]})
    values = np.r_[np.full(len(fluid), 2), np.full(len(floor), 0)].astype(np.int8)
    classes = xr.DataArray(values, dims="particle", attrs={
        "flag_values": np.array([0, 1, 2, 3], np.int8),
        "flag_meanings": "undefined neither rotation_dominated strain_dominated"})
    return frame, classes


def test_flow_classes_show_fluid_only_in_the_side_view():
    frame, classes = _dam_break_frame()
    fig = plot.plot_flow_classes(frame, classes)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["walls (no class)", "rotation dominated"]  # walls are not "undefined"
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "z [m]"
    plt.close(fig)
