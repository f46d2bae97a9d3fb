"""solver.run_setup: the particle table, the scene's stages, the threads."""

from types import SimpleNamespace

import numba
import numpy as np
import pytest

from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_TRACER, NO_PARENT
from solver.run_setup import ParticleTable, provisional_output, run_stages, set_threads


def _particles(n=3):
    return SimpleNamespace(id=np.arange(n), mass=np.full(n, 2.0),
                           kind=np.array([KIND_FLUID] * (n - 1) + [KIND_BOUNDARY]))


def test_the_table_holds_the_particles_and_grows_by_continuing_ids():
    table = ParticleTable(_particles())
    assert table.size == 3 and not table.has_parent
    table.extend(np.array([3, 4]), 0.0, KIND_TRACER, parent=np.array([0, 1]))
    assert table.size == 5
    assert table.mass.tolist() == [2.0, 2.0, 2.0, 0.0, 0.0]
    assert table.kind.tolist() == [0, 0, 1, 2, 2]
    assert table.parent.tolist() == [NO_PARENT] * 3 + [0, 1]


def test_the_table_refuses_ids_out_of_order():
    particles = _particles()
    particles.id = np.array([0, 2, 1])
    with pytest.raises(ValueError, match="0 .. n-1"):
        ParticleTable(particles)
    with pytest.raises(ValueError, match="continue the table"):
        ParticleTable(_particles()).extend(np.array([4]), 1.0, KIND_FLUID)


def test_a_scene_without_inlet_or_tracers_has_no_stage():
    scene = SimpleNamespace(inlet=None, tracers=None)
    assert run_stages(scene, _particles(), ParticleTable(_particles())) == []


def test_the_history_is_provisional_until_tracers_are_seeded():
    later = SimpleNamespace(provisional_output=True, start=0.5)
    assert provisional_output([later], None)
    assert provisional_output([later], 0.4)  # resumed before the seeding
    assert not provisional_output([later], 0.6)
    assert not provisional_output([SimpleNamespace(provisional_output=False, start=0.0)], None)


def test_set_threads_sets_and_reports_numba_s_count():
    before = numba.get_num_threads()
    try:
        assert set_threads(None) == before
        assert set_threads(1) == 1 == numba.get_num_threads()
    finally:
        numba.set_num_threads(before)
