"""flowstruct.io.readers.pysph_domain.domain_attributes: a PySPH run's periodic box (given as
DomainManager keywords or a DomainManager, since the files do not record it) as the
``periodic``, ``domain_lower`` and ``domain_upper`` attributes; refusals name the keyword."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flowstruct.io.readers import open_pysph
from flowstruct.io.readers.pysph_domain import domain_attributes

DATA = Path(__file__).resolve().parents[3] / "data"
PYSPH_TG = DATA / "pysph_taylor_green"
TG_DOMAIN = dict(xmin=0, xmax=1, ymin=0, ymax=1, periodic_in_x=True, periodic_in_y=True)
LOWER, UPPER = (0.1, 0.2, 0.3), (0.9, 0.8, 0.7)  # the first frame's particle extent


def test_periodic_axes_take_their_bounds_and_the_others_the_particles_extent():
    got = domain_attributes(dict(xmin=-1, xmax=2, periodic_in_x=True, n_layers=2, props=[]),
                            3, LOWER, UPPER)
    np.testing.assert_array_equal(got["periodic"], [1, 0, 0])
    assert got["periodic"].dtype == np.int8
    np.testing.assert_array_equal(got["domain_lower"], [-1.0, 0.2, 0.3])
    np.testing.assert_array_equal(got["domain_upper"], [2.0, 0.8, 0.7])
    # Bounds of an axis without periodicity are kept as the box.
    got = domain_attributes(dict(ymin=0, ymax="1.5"), 2, LOWER[:2], UPPER[:2])
    np.testing.assert_array_equal(got["periodic"], [0, 0])
    np.testing.assert_array_equal(got["domain_upper"], [0.9, 1.5])


def test_a_domain_manager_is_read_through_its_manager():
    # pysph.base.nnps.DomainManager keeps the keywords on its ``manager``.
    manager = SimpleNamespace(xmin=0.0, xmax=1.0, ymin=0.0, ymax=2.0, zmin=0.0, zmax=0.0,
                              periodic_in_x=True, periodic_in_y=True, periodic_in_z=False,
                              mirror_in_x=False, mirror_in_y=False, mirror_in_z=False)
    got = domain_attributes(SimpleNamespace(manager=manager), 2, LOWER[:2], UPPER[:2])
    np.testing.assert_array_equal(got["periodic"], [1, 1])
    np.testing.assert_array_equal(got["domain_upper"], [1.0, 2.0])  # zmin = zmax = 0 ignored


@pytest.mark.parametrize(("domain", "message"), [
    (dict(xmin=0, xmax=float("inf")), r"domain\['xmax'\] = inf: expected a finite number"),
    (dict(xmin="left", xmax=1), r"domain\['xmin'\] = 'left': expected a number"),
    (dict(ymin=2, ymax=2), "ymin = 2 is not below ymax = 2"),
    (dict(periodic_in_y=True, ymin=0), r"'periodic_in_y'\] is true but 'ymin' and 'ymax'"),
])
def test_bounds_that_are_no_box_are_refused_by_keyword(domain, message):
    with pytest.raises(ValueError, match=message):
        domain_attributes(domain, 2, LOWER[:2], UPPER[:2])


def test_the_given_extent_is_not_changed():
    lower = np.array(LOWER)
    domain_attributes(dict(xmin=-5, xmax=5), 3, lower, UPPER)
    np.testing.assert_array_equal(lower, LOWER)


def test_pysph_domain_errors_name_the_keyword():
    pattern = str(PYSPH_TG / "*.hdf5")
    with pytest.raises(ValueError, match=r"'periodic_in_x'\] is true but 'xmin' and 'xmax'"):
        open_pysph(pattern, domain=dict(periodic_in_x=True))
    with pytest.raises(ValueError, match=r"unknown keyword\(s\) \['x_min'\]"):
        open_pysph(pattern, domain=dict(x_min=0))
    with pytest.raises(ValueError, match=r"'periodic_in_z'\] is true in a 2D run"):
        open_pysph(pattern, domain=dict(TG_DOMAIN, zmin=0, zmax=1, periodic_in_z=True))
    with pytest.raises(ValueError, match="mirror boundaries"):
        open_pysph(pattern, domain=dict(TG_DOMAIN, mirror_in_y=True))
    with pytest.raises(ValueError, match="xmin = 1 is not below xmax = 0"):
        open_pysph(pattern, domain=dict(TG_DOMAIN, xmin=1, xmax=0))
    with pytest.raises(TypeError, match="DomainManager"):
        open_pysph(pattern, domain=42)
    # Only x periodic: y takes the particles' extent.
    ds = open_pysph(pattern, domain=dict(xmin=0, xmax=1, periodic_in_x=True))
    np.testing.assert_array_equal(ds.attrs["periodic"], [1, 0])
    y = ds.position.isel(time=0, space=1).values
    assert ds.attrs["domain_lower"][1] == y.min() and ds.attrs["domain_upper"][1] == y.max()
