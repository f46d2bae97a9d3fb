"""flowstruct.api: the one declaration of a public name, and what is made from it."""

import pytest

import flowstruct
from flowstruct import api


@pytest.fixture
def scratch():
    """Declarations made by a test are taken back after it."""
    before = dict(api.PUBLIC)
    yield
    api.PUBLIC.clear()
    api.PUBLIC.update(before)


def test_public_returns_the_object_and_declares_it(scratch):
    def sample_measure(ds):
        return ds

    assert api.public(sample_measure) is sample_measure
    decorated = api.public(accessor="dataset", fields=("sample",))(sample_measure)
    assert decorated is sample_measure  # declaring twice the same object is harmless
    entry = api.PUBLIC["sample_measure"]
    assert (entry.obj, entry.accessor, entry.fields) == (sample_measure, "dataset", ("sample",))
    assert "sample" in api.fields()
    assert api.accessor_methods()["sample_measure"] == (sample_measure, "dataset")
    assert "sample_measure" in api.names(__name__)
    assert "sample_measure" not in api.names("flowstruct")  # declared outside the package


def test_a_name_declared_twice_or_an_unknown_accessor_is_refused(scratch):
    def velocity_gradient(ds):
        return ds

    with pytest.raises(ValueError, match="declared twice"):
        api.public(velocity_gradient)
    with pytest.raises(ValueError, match="accessor must be one of"):
        api.public(accessor="sideways")


def test_the_package_namespace_all_and_parts_come_from_the_declarations():
    assert sorted(flowstruct.__all__) == sorted(api.names())
    for name in flowstruct.__all__:
        assert getattr(flowstruct, name) is api.PUBLIC[name].obj
    # Each part's __all__ is its share, and the parts together are the whole.
    parts = [flowstruct.io, flowstruct.gradients, flowstruct.eulerian, flowstruct.lagrangian,
             flowstruct.structures, flowstruct.batch, flowstruct.export]
    names = [n for part in parts for n in api.names(part.__name__)]
    assert sorted(names) == sorted(flowstruct.__all__)
    assert flowstruct.eulerian.__all__ == api.names("flowstruct.eulerian")
    assert flowstruct.eulerian.qr_pdf is flowstruct.qr_pdf


def test_accessor_methods_are_made_from_the_declarations():
    import xarray as xr

    methods = {n for n in dir(xr.Dataset().flowstruct) if not n.startswith("_")}
    assert methods == set(api.accessor_methods())


def test_accessor_methods_call_their_function(monkeypatch):
    """Each accessor kind passes the Dataset where the function takes it."""
    import numpy as np

    x = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0)), -1).reshape(-1, 2)
    v = np.stack([-x[:, 1], x[:, 0]], -1)  # solid rotation
    flowstruct_ds = flowstruct.from_arrays(x, v, 1.0, np.ones(len(x)), 1.3)
    acc = flowstruct_ds.flowstruct
    # "dataset": f(ds, ...); "after": f(x, ds, ...)
    pairs = acc.make_pairs([0, 7], radius=2.0)
    assert pairs.equals(flowstruct.make_pairs(flowstruct_ds, [0, 7], radius=2.0))
    A = flowstruct.velocity_gradient(flowstruct_ds)
    assert acc.velocity_gradient().equals(A)
    S = acc.smooth_vgt(A, 0.5)
    assert S.equals(flowstruct.smooth_vgt(A, flowstruct_ds, 0.5))
    # "tensor": A given is used as is; "invariants": f(invariants(A))
    assert acc.vorticity().equals(flowstruct.vorticity(A))
    assert acc.vorticity(A).equals(flowstruct.vorticity(A))
    assert acc.classify_flow(A).equals(flowstruct.classify_flow(flowstruct.invariants(A)))
