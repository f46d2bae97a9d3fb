"""Structure measurements (flowstruct.structures.properties.structure_properties) on
hand-made blobs whose answers are known in closed form: lattice rectangles labelled by
hand, with a VGT given per particle, so that every sum is a finite sum of known terms."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.structures.properties import structure_properties

RHO = 1000.0


def _lattice(nx, ny, dx, origin=(0.0, 0.0)):
    """Cell-centred ``nx x ny`` lattice of spacing ``dx`` from ``origin``."""
    gx = origin[0] + (np.arange(nx) + 0.5) * dx
    gy = origin[1] + (np.arange(ny) + 0.5) * dx
    x, y = np.meshgrid(gx, gy, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel()])


def _tensor(A, n):
    return xr.DataArray(np.broadcast_to(np.asarray(A, float), (n,) + np.shape(A)).copy(),
                        dims=("particle", "i", "j"))


def _labels(values):
    return xr.DataArray(np.asarray(values, np.int64), dims="particle",
                        attrs={"kind": "rotation"})


def _discrete_var(n, dx):
    """Variance of ``n`` equally spaced points ``dx`` apart: ``dx^2 (n^2 - 1) / 12``."""
    return dx ** 2 * (n * n - 1) / 12.0


@pytest.fixture(scope="module")
def two_blobs():
    """Structure 0: a 10 x 4 rectangle in solid rotation ``w = 3`` (A = [[0, -w], [w, 0]]);
    structure 1: a 3 x 3 square in pure strain ``s = 2`` (A = diag(s, -s)), moving at
    (1, -2); four particles in no structure between them."""
    dx = 0.1
    rect = _lattice(10, 4, dx)                       # x in (0, 1), y in (0, 0.4)
    square = _lattice(3, 3, dx, origin=(2.0, 1.0))   # centred at (2.15, 1.15)
    loose = _lattice(2, 2, dx, origin=(1.5, 1.5))
    x = np.vstack([rect, square, loose])
    w, s = 3.0, 2.0
    v = np.zeros_like(x)
    v[:40] = w * np.column_stack([-(x[:40, 1] - 0.2), x[:40, 0] - 0.5])
    v[40:49] = (1.0, -2.0)
    A = np.zeros((len(x), 2, 2))
    A[:40] = [[0.0, -w], [w, 0.0]]
    A[40:49] = [[s, 0.0], [0.0, -s]]
    A[49:] = np.nan  # unlabelled: never read
    label = np.r_[np.zeros(40), np.ones(9), -np.ones(4)].astype(np.int64)
    ds = flowstruct.from_arrays(x, v, RHO * dx * dx, np.full(len(x), RHO), 1.3 * dx,
                                gravity=np.array([0.0, -9.81]))
    vgt = xr.DataArray(A, dims=("particle", "i", "j"))
    return ds, _labels(label), vgt, dict(dx=dx, w=w, s=s)


def test_count_volume_centroid_and_mean_velocity_are_the_exact_sums(two_blobs):
    ds, labels, vgt, k = two_blobs
    props = structure_properties(ds, labels, vgt=vgt)
    area = k["dx"] ** 2
    np.testing.assert_array_equal(props.n_particles.values, [40, 9])
    np.testing.assert_allclose(props.volume.values, [40 * area, 9 * area], rtol=1e-13)
    np.testing.assert_allclose(props.centroid.values, [[0.5, 0.2], [2.15, 1.15]],
                               rtol=1e-13)
    # The rotation about the rectangle's centre has zero mean; the square moves as one.
    np.testing.assert_allclose(props.mean_velocity.values, [[0.0, 0.0], [1.0, -2.0]],
                               atol=1e-13)


def test_second_moments_give_the_principal_axes_and_semi_axes(two_blobs):
    """A rectangle of lattice points: moments ``dx^2 (n^2 - 1) / 12`` along its sides; the
    semi-axes of the uniform ellipse with them, ``sqrt(4 var)`` in 2D, largest first along
    x (sign: largest component positive); the square's two are equal."""
    ds, labels, vgt, k = two_blobs
    props = structure_properties(ds, labels, vgt=vgt)
    dx = k["dx"]
    expected = np.sqrt(4 * np.array([[_discrete_var(10, dx), _discrete_var(4, dx)],
                                     [_discrete_var(3, dx), _discrete_var(3, dx)]]))
    np.testing.assert_allclose(props.axis_length.values, expected, rtol=1e-10)
    np.testing.assert_allclose(props.principal_axes.values[0], np.eye(2), atol=1e-12)
    assert props.principal_axes.dims == ("structure", "axis", "space")


def test_rotated_rectangle_has_its_long_axis_along_the_rotation():
    dx, angle = 0.05, np.deg2rad(30.0)
    x = _lattice(20, 4, dx) - (0.5, 0.1)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    x = x @ rot.T + (3.0, 4.0)
    ds = flowstruct.from_arrays(x, np.zeros_like(x), RHO * dx * dx, np.full(len(x), RHO),
                                1.3 * dx)
    props = structure_properties(ds, _labels(np.zeros(len(x))),
                                 vgt=_tensor(np.zeros((2, 2)), len(x)))
    np.testing.assert_allclose(props.centroid.values[0], [3.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(props.principal_axes.values[0, 0],
                               [np.cos(angle), np.sin(angle)], atol=1e-12)
    np.testing.assert_allclose(props.axis_length.values[0],
                               np.sqrt(4 * np.array([_discrete_var(20, dx),
                                                     _discrete_var(4, dx)])), rtol=1e-10)


def test_circulation_strain_rate_and_invariants_of_known_tensors(two_blobs):
    """Solid rotation w: vorticity 2w, so circulation 2w x area (Stokes); |S| = 0, Q = det A
    = w^2, P = 0, Delta = P^2 - 4Q = -4w^2. Pure strain s: no circulation, |S| = sqrt(2) s,
    Q = -s^2, Delta = 4s^2."""
    ds, labels, vgt, k = two_blobs
    props = structure_properties(ds, labels, vgt=vgt)
    w, s, area = k["w"], k["s"], k["dx"] ** 2
    np.testing.assert_allclose(props.circulation.values, [2 * w * 40 * area, 0.0],
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(props.mean_strain_rate.values, [0.0, np.sqrt(2) * s],
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(props.mean_P.values, [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(props.mean_Q.values, [w ** 2, -s ** 2], rtol=1e-13)
    np.testing.assert_allclose(props.mean_Delta.values, [-4 * w ** 2, 4 * s ** 2],
                               rtol=1e-13)
    assert "mean_R" not in props and "mean_vorticity" not in props  # 2D


def test_attributes_units_and_single_frame_shape(two_blobs):
    ds, labels, vgt, _ = two_blobs
    props = structure_properties(ds, labels, vgt=vgt)
    assert "time" not in props.dims  # labels without time: one frame out
    units = {name: var.attrs["units"] for name, var in props.data_vars.items()}
    assert units["volume"] == "m2" and units["centroid"] == "m"
    assert units["circulation"] == "m2 s-1" and units["mean_velocity"] == "m s-1"
    assert units["mean_strain_rate"] == "s-1" and units["n_particles"] == "1"
    for name, var in props.data_vars.items():
        assert var.attrs["long_name"], name
    assert props.attrs["kind"] == "rotation" and props.attrs["dimension"] == 2
    np.testing.assert_array_equal(props.attrs["gravity"], [0.0, -9.81])
    np.testing.assert_array_equal(props.attrs["period"], [0.0, 0.0])


def test_particles_without_volume_or_vgt_are_left_out_of_their_sums(two_blobs):
    """A NaN density drops the particle from every sum; a NaN VGT only from the VGT's
    means (which stay the same: they are means over the particles that have one), while
    the circulation loses that particle's share."""
    ds, labels, vgt, k = two_blobs
    ds = ds.copy(deep=True)
    ds["density"].values[..., 0] = np.nan
    A = vgt.copy(deep=True)
    A.values[1] = np.nan
    props = structure_properties(ds, labels, vgt=A)
    area, w = k["dx"] ** 2, k["w"]
    assert int(props.n_particles[0]) == 39
    np.testing.assert_allclose(float(props.volume[0]), 39 * area, rtol=1e-13)
    np.testing.assert_allclose(float(props.circulation[0]), 2 * w * 38 * area, rtol=1e-13)
    np.testing.assert_allclose(float(props.mean_Q[0]), w ** 2, rtol=1e-13)


def test_periodic_centroid_is_the_circular_mean_across_the_seam():
    """Two columns of particles at x = 0.05 and x = 0.95 of a unit periodic box are one
    blob 0.1 wide centred on the seam: centroid x = 0 (not 0.5), and the x moment the
    minimum-image one, (0.05)^2."""
    dx = 0.1
    y = (np.arange(5) + 0.5) * dx
    x = np.vstack([np.column_stack([np.full(5, 0.05), y]),
                   np.column_stack([np.full(5, 0.95), y])])
    ds = flowstruct.from_arrays(x, np.zeros_like(x), RHO * dx * dx, np.full(10, RHO),
                                1.3 * dx, periodic=np.array([1, 0]),
                                domain_lower=np.array([0.0, 0.0]),
                                domain_upper=np.array([1.0, 1.0]))
    props = structure_properties(ds, _labels(np.zeros(10)),
                                 vgt=_tensor(np.zeros((2, 2)), 10))
    cx = float(props.centroid[0, 0])
    assert min(cx, 1.0 - cx) < 1e-12
    np.testing.assert_allclose(float(props.centroid[0, 1]), 0.25, rtol=1e-13)
    lengths = props.axis_length.values[0]
    # y: 5 points (var 2 dx^2) is the long axis; x: +-0.05 about the seam (var 0.0025).
    np.testing.assert_allclose(lengths, np.sqrt(4 * np.array([2 * dx ** 2, 0.05 ** 2])),
                               rtol=1e-10)
    np.testing.assert_array_equal(props.attrs["period"], [1.0, 0.0])


def test_3d_mean_vorticity_and_its_axis():
    """A 3 x 3 x 3 cube in solid rotation w about (1, 1, 0)/sqrt(2): mean vorticity 2w
    along it, volume 27 dx^3 in m3, the 3D invariants (Q = w^2, R = 0)."""
    dx, w = 0.1, 1.5
    g = (np.arange(3) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    Omega = w * np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    ds = flowstruct.from_arrays(x, x @ Omega.T, RHO * dx ** 3, np.full(27, RHO), 1.3 * dx)
    props = structure_properties(ds, _labels(np.zeros(27)), vgt=_tensor(Omega, 27))
    np.testing.assert_allclose(props.mean_vorticity.values[0], 2 * w * n, atol=1e-13)
    np.testing.assert_allclose(props.vorticity_axis.values[0], n, atol=1e-13)
    np.testing.assert_allclose(float(props.volume[0]), 27 * dx ** 3, rtol=1e-13)
    np.testing.assert_allclose(float(props.mean_Q[0]), w ** 2, rtol=1e-13)
    np.testing.assert_allclose(float(props.mean_R[0]), 0.0, atol=1e-15)
    assert props.volume.attrs["units"] == "m3" and "circulation" not in props


def test_frames_with_fewer_structures_are_padded():
    """Two frames, two structures then one: the second frame's missing structure has
    n_particles 0 and NaN measures; the time coordinate is the labels'."""
    dx = 0.1
    x = _lattice(4, 2, dx)
    ds = flowstruct.from_arrays(np.stack([x, x]), np.zeros((2, 8, 2)), RHO * dx * dx,
                                np.full((2, 8), RHO), 1.3 * dx, time=[0.0, 0.5])
    labels = xr.DataArray(np.array([[0, 0, 0, 0, 1, 1, 1, 1], [0] * 4 + [-1] * 4]),
                          dims=("time", "particle"), coords={"time": [0.0, 0.5]})
    A = xr.DataArray(np.zeros((2, 8, 2, 2)), dims=("time", "particle", "i", "j"))
    props = structure_properties(ds, labels, vgt=A)
    np.testing.assert_array_equal(props.n_particles.values, [[4, 4], [4, 0]])
    assert np.isnan(props.volume.values[1, 1]) and np.isnan(props.centroid.values[1, 1]).all()
    # Lattice order is x-major: the first four particles are the columns x = 0.05, 0.15.
    np.testing.assert_allclose(props.centroid.values[:, 0], [[0.1, 0.1]] * 2, rtol=1e-13)
    np.testing.assert_allclose(props.centroid.values[0, 1], [0.3, 0.1], rtol=1e-13)
    np.testing.assert_array_equal(props.time.values, [0.0, 0.5])


def test_the_vgt_is_estimated_when_not_given():
    """Without ``vgt``: the corrected estimate (exact for a linear field) of a lattice in
    solid rotation w gives circulation 2w x area to rounding."""
    dx, w = 0.1, 2.0
    x = _lattice(8, 8, dx)
    v = w * np.column_stack([-x[:, 1], x[:, 0]])
    ds = flowstruct.from_arrays(x, v, RHO * dx * dx, np.full(len(x), RHO), 1.3 * dx)
    props = structure_properties(ds, _labels(np.zeros(len(x))).assign_attrs(eps_A=0.0))
    np.testing.assert_allclose(float(props.circulation[0]), 2 * w * 64 * dx * dx, rtol=1e-8)
