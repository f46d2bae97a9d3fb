"""Structure labels (flowstruct.label_structures) on flows whose structures are known."""

import numpy as np
import pytest
import xarray as xr
from _structure_flows import taylor_green, vortex_frames
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as csgraph_components
from scipy.spatial import cKDTree

import flowstruct
from flowstruct.gradients.periodic import minimum_image, periodic_box
from flowstruct.structures.labels import connected_components, kind_codes

CENTRES = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [0.5, 0.5]])
SIGNS = np.array([1, -1, -1, 1])


@pytest.fixture(scope="module")
def tg():
    ds = taylor_green(n=40, frames=4)
    labels = flowstruct.label_structures(ds).compute()
    return ds, labels, flowstruct.structure_properties(ds, labels)


def _match(centroids):
    """Index of the exact vortex centre nearest each centroid, and the distance."""
    d = minimum_image(centroids[:, None, :] - CENTRES[None], np.array([1.0, 1.0]))
    dist = np.linalg.norm(d, axis=-1)
    return dist.argmin(axis=1), dist.min(axis=1)


def test_taylor_green_four_vortices_at_the_exact_centres(tg):
    """Four rotation structures per frame (the rotation dominated squares touch at their
    corners: only the co-rotation rule keeps them apart), each centroid within h of its
    vortex centre (the squares are symmetric about it: only the particles' disorder moves
    the centroid), one per centre."""
    ds, labels, props = tg
    h = ds.attrs["smoothing_length"]
    for t in range(ds.sizes["time"]):
        assert int(labels.isel(time=t).max()) == 3
        which, dist = _match(props.centroid.isel(time=t).values)
        assert sorted(which) == [0, 1, 2, 3]
        assert dist.max() < h


def test_taylor_green_circulation_signs_and_values(tg):
    """Each square |x - xc| + |y - yc| < 1/4 holds circulation exactly +-1 (signs + - - +).
    Tolerance 5%: the region's edge, where |omega| reaches 2 pi, is resolved to about half
    a spacing (1/80), i.e. ~ 4 x 0.35 x 2 pi x 1/160 = 5.5% at worst if every edge particle
    erred one way; measured 0.9-3.9% over the 4 frames, following the regions' areas (up to
    3% off the exact 1/8: the boundary, not the vorticity, is the error; eps_A = 0 gives
    the same spread)."""
    _, _, props = tg
    for t in range(props.sizes["time"]):
        which, _ = _match(props.centroid.isel(time=t).values)
        circulation = props.circulation.isel(time=t).values
        np.testing.assert_array_equal(np.sign(circulation), SIGNS[which])
        np.testing.assert_allclose(circulation, SIGNS[which], rtol=0.05)


def test_without_the_sense_rule_the_touching_cells_join(tg):
    ds, _, _ = tg
    joined = flowstruct.label_structures(ds.isel(time=[0]), same_sense=False).compute()
    assert int(joined.max()) == 0  # the periodic lattice of cells is one component


def test_labels_are_deterministic_and_by_size(tg):
    ds, labels, props = tg
    again = flowstruct.label_structures(ds).compute()
    xr.testing.assert_equal(labels, again)
    n = props.n_particles.values
    assert (np.diff(n, axis=1) <= 0).all()
    assert labels.attrs["units"] == "1" and "long_name" in labels.attrs


def test_lazy_labels_frame_by_frame(tg):
    ds, labels, _ = tg
    lazy = flowstruct.label_structures(ds.chunk({"time": 1}))
    assert lazy.chunks is not None
    xr.testing.assert_equal(lazy.compute(), labels)


def test_reuses_a_classification(tg):
    ds, labels, _ = tg
    A = flowstruct.smooth_vgt(flowstruct.velocity_gradient(ds), ds, 0.5)
    classes = flowstruct.classify_flow(flowstruct.invariants(flowstruct.normalise_vgt(A)))
    reused = flowstruct.label_structures(ds, classes=classes, vgt=A).compute()
    xr.testing.assert_equal(reused, labels)
    # Table I / Fig. 1 names: the TG centres are (numerically) foci or centres
    strain = flowstruct.label_structures(ds.isel(time=[0]), "strain", vgt=A.isel(time=[0]))
    assert int(strain.max()) >= 0


@pytest.mark.parametrize("dim, periodic, n, radius", [
    (3, [1, 0, 1], 3000, 0.045), (3, [0, 0, 0], 3000, 0.045), (2, [1, 1], 4000, 0.012),
    (2, [0, 1], 4000, 0.012)])
def test_components_agree_with_scipy_on_random_points(dim, periodic, n, radius):
    """The cell-list union-find (slabs in parallel, then the pairs across slabs) gives the
    partition of cKDTree pairs + csgraph, periodic axes included."""
    x = np.random.default_rng(3).uniform(0, 1, (n, dim))
    box = periodic_box({"periodic": periodic, "domain_lower": [0] * dim,
                        "domain_upper": [1] * dim}, dim)
    ours = connected_components(x, np.zeros((n, 0)), box, radius, 1)
    # cKDTree wraps every axis given a box: a box far longer than the data makes an axis
    # effectively non-periodic.
    tree = cKDTree(x, boxsize=[1.0 if p else 1e9 for p in periodic])
    pairs = tree.query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    count, theirs = csgraph_components(graph, directed=False)
    assert 1 < count < n  # neither trivial case
    # Same partition: a bijection between the two labellings.
    assert len(set(zip(ours, theirs))) == len(set(ours)) == len(set(theirs))


def test_kind_names():
    assert kind_codes("rotation", 3) == ("flow", 1)
    assert kind_codes("S1_UF_C", 3) == ("topology", 1)
    assert kind_codes("saddle", 2) == ("topology", 5)
    with pytest.raises(ValueError, match="one of"):
        kind_codes("vortex", 2)


def test_an_isolated_vortex_is_one_structure():
    ds = vortex_frames([[(0.1, -0.2)]], n=50)
    labels = flowstruct.label_structures(ds).compute()
    assert int(labels.max()) == 0


def _bincount_reference(x, volume, v, A, label, box):
    """The per-structure sums as numpy.bincount reductions (the implementation before the
    compiled passes): the compiled ones must agree to rounding."""
    count = int(label.max()) + 1
    ok = (label >= 0) & np.isfinite(volume) & np.isfinite(x).all(axis=1)
    lab, x, volume, v, A = label[ok], x[ok], volume[ok], v[ok], A[ok]
    fine = np.isfinite(A).all(axis=(1, 2))
    wa = np.where(fine, volume, 0.0)
    A = np.where(fine[:, None, None], A, 0.0)

    def sums(w):
        return np.bincount(lab, weights=w, minlength=count)

    total, total_a = sums(volume), sums(wa)
    centre = np.empty((count, x.shape[1]))
    for k in range(x.shape[1]):
        if box.periodic[k]:
            angle = 2 * np.pi * (x[:, k] - box.lower[k]) / (box.upper[k] - box.lower[k])
            mean = np.mod(np.arctan2(sums(volume * np.sin(angle)),
                                     sums(volume * np.cos(angle))), 2 * np.pi)
            centre[:, k] = box.lower[k] + (box.upper[k] - box.lower[k]) * mean / (2 * np.pi)
        else:
            centre[:, k] = sums(volume * x[:, k]) / total
    sep = minimum_image(x - centre[lab], box.period)
    moment = np.array([[sums(volume * sep[:, i] * sep[:, j]) / total
                        for j in range(x.shape[1])] for i in range(x.shape[1])])
    inv = flowstruct.invariants(xr.DataArray(A, dims=("particle", "i", "j"),
                                             attrs={"units": "s-1"}))
    omega = A[:, 1, 0] - A[:, 0, 1]
    strain = np.sqrt(((0.5 * (A + np.swapaxes(A, 1, 2))) ** 2).sum(axis=(1, 2)))
    return {"n_particles": np.bincount(lab, minlength=count), "volume": total,
            "centroid": centre, "eigenvalues": np.linalg.eigvalsh(moment.transpose(2, 0, 1)),
            "mean_velocity": np.stack([sums(volume * v[:, k]) / total for k in range(2)], -1),
            "circulation": sums(wa * omega), "mean_strain_rate": sums(wa * strain) / total_a,
            **{f"mean_{n}": sums(wa * inv[n].values) / total_a for n in inv.data_vars}}


def test_compiled_sums_equal_the_bincount_reference(tg):
    """Periodic 2D frame with particles lacking a VGT or a position: every property as the
    bincount reductions, to rounding."""
    ds, labels, _ = tg
    frame = ds.isel(time=0).load()
    A = flowstruct.velocity_gradient(frame).values.copy()
    A[::37] = np.nan
    frame["position"].values[5] = np.nan
    label = labels.isel(time=0).values
    box = periodic_box(ds.attrs, 2)
    props = flowstruct.structure_properties(frame, labels.isel(time=0),
                                            vgt=xr.DataArray(A, dims=("particle", "i", "j")))
    ref = _bincount_reference(frame.position.values, (frame.mass / frame.density).values,
                              frame.velocity.values, A, label, box)
    np.testing.assert_array_equal(props.n_particles.values, ref.pop("n_particles"))
    length = props.axis_length.values
    np.testing.assert_allclose(length[:, ::-1] ** 2 / 4, ref.pop("eigenvalues"), rtol=1e-10,
                               atol=1e-16)
    for name, value in ref.items():
        np.testing.assert_allclose(props[name].values, value, rtol=1e-11, atol=1e-14,
                                   err_msg=name)
