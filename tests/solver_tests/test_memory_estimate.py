"""solver.memory_estimate: the memory a run needs from its scene alone, against the arrays a
stepper and a particle set actually hold, and the estimate's composition (baseline, margin,
arrays, cells, the history's chunk cache). The bound on a whole run's measured peak is
test_preflight's."""

from __future__ import annotations

import numpy as np
import pytest

from solver import memory_estimate as me
from solver.backends.cpu import PAIR_BLOCKS
from solver.core.history import CHUNK_PARTICLES
from solver.core.kernels import SUPPORT
from solver.core.neighbours import VERLET_SKIN, make_grid
from solver.geometry import build_particles
from solver.runner import make_stepper
from solver.scene import load_scene


def _scene(name="dam_break_2d", **overrides):
    spacing = {"dam_break_2d": 0.05, "dam_break_3d": 0.1}[name]
    return load_scene(name, overrides={"spacing": spacing, **overrides})


def _array_bytes(obj, seen=None):
    """Bytes of the numpy arrays an object of the solver holds, its records included."""
    seen = set() if seen is None else seen
    total = 0
    for value in (vars(obj).values() if hasattr(obj, "__dict__") else ()):
        if id(value) in seen:
            continue
        seen.add(id(value))
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif type(value).__module__.startswith("solver"):
            total += _array_bytes(value, seen)
    return total


@pytest.mark.parametrize("name", ["dam_break_2d", "dam_break_3d"])
@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("scheme", ["paper", "delta"])
def test_a_new_stepper_holds_less_than_the_count_per_particle(name, precision, scheme):
    """Measured: the arrays of a stepper just made (its state; the neighbour list and the
    passes' transients come later), and the particle set it was made from."""
    scene = _scene(name, **{"numerics.precision": precision, "numerics.scheme": scheme})
    particles = build_particles(scene)
    n = len(particles)
    held = _array_bytes(make_stepper(scene, particles, "cpu")) / n
    per_particle = me.bytes_per_particle(scene)
    assert 0 < held < per_particle
    # The geometry's particles (float64) and the table's parents (int64): counted exactly.
    built = sum(a.nbytes for a in (particles.position, particles.velocity, particles.mass,
                                   particles.kind, particles.id)) / n + 8
    assert built == 25 + 16 * scene.dimension
    assert held + built < per_particle


def test_item_size_and_list_capacity():
    scene = _scene()
    assert me.item_size(scene) == 8
    assert me.item_size(_scene(**{"numerics.precision": "float32"})) == 4
    grow = ((SUPPORT + VERLET_SKIN) / SUPPORT) ** 2
    assert me.list_capacity(scene) == int(1.5 * scene.neighbours * grow) + 8
    assert me.list_capacity(scene) > scene.neighbours  # room beyond the target count
    more = _scene(neighbours=2 * scene.neighbours)
    assert me.list_capacity(more) > me.list_capacity(scene)


def test_the_schemes_and_shifting_add_their_arrays():
    dim, item = 2, 8
    paper, delta, corrected = (me.bytes_per_particle(_scene(**{"numerics.scheme": s}))
                               for s in ("paper", "delta", "corrected"))
    assert delta - paper == 2 * item  # the carried density's rate and last value
    assert corrected > delta
    shifted = me.bytes_per_particle(_scene(**{"numerics.shifting": 0.1}))
    assert shifted - paper == dim * item  # the shifting gradient
    # Per fluid particle: the force pass's layers, which the corrected scheme never touches.
    fluid = me.bytes_per_fluid_particle(_scene())
    assert fluid == PAIR_BLOCKS * (2 * dim + 1) * item + 8 * (2 * dim + 2)
    assert me.bytes_per_fluid_particle(_scene(**{"numerics.scheme": "corrected"})) == \
        8 * (2 * dim + 2)


@pytest.mark.parametrize("name", ["dam_break_2d", "dam_break_3d"])
def test_the_cells_bound_the_grid_of_the_search(name):
    scene = _scene(name)
    dom = scene.domain
    grid = make_grid(dom.lower, dom.upper, dom.periodic,
                     (SUPPORT + VERLET_SKIN) * scene.smoothing_length)
    assert grid.total_cells <= me.cell_count(scene) <= 1.3 * grid.total_cells
    assert me.BYTES_PER_CELL >= 8 + 8 + 8 + 4  # two starts, the fill pointer, the prefix


def test_the_history_cache_counts_whole_chunks_up_to_the_cache(monkeypatch):
    monkeypatch.setattr(me, "_chunk_cache", lambda: 1e6)
    scene = _scene()  # 2D: x, y, vx, vy, density, pressure
    assert me.history_cache_bytes(scene, 10, 2) == 6 * 2 * (10 + CHUNK_PARTICLES) * 8
    assert me.history_cache_bytes(scene, 10**6, 100) == 6 * 1e6  # each cache full
    half = _scene(**{"output.precision": "float32"})
    assert me.history_cache_bytes(half, 10, 2) == 6 * 2 * (10 + CHUNK_PARTICLES) * 4


def test_the_chunk_cache_is_netcdf4s():
    netCDF4 = pytest.importorskip("netCDF4")
    assert me._chunk_cache() == float(netCDF4.get_chunk_cache()[0])


def test_memory_bytes_is_the_baseline_plus_the_margin_of_the_counts(monkeypatch):
    monkeypatch.setattr(me, "_chunk_cache", lambda: 0.0)  # the arrays alone
    scene = _scene()
    assert me.memory_bytes(scene, (0, 0, 0, 0)) == me.BASELINE_BYTES
    expected = me.BASELINE_BYTES + me.MEMORY_MARGIN * (
        100 * me.bytes_per_particle(scene) + 60 * me.bytes_per_fluid_particle(scene)
        + 1000 * me.BYTES_PER_CELL)
    assert me.memory_bytes(scene, (100, 60, 1000, 5)) == pytest.approx(expected, rel=1e-15)
    assert me.MEMORY_MARGIN > 1.0
