"""The interface between the stepper and a backend (solver.backends.ops).

- :class:`StepperOps` documents every method, and both backends (and the CPU's parity
  mode) implement each with its signature;
- :func:`row_specs` holds the state, the rates, the predictor-corrector's buffers and
  exactly the arrays each scheme's switches ask for, with their shapes and dtypes;
- :func:`initial_values` casts the given rows and zeroes the others;
- :class:`HeldArrays` builds the passes' records from the arrays it holds now, and
  :meth:`HeldArrays.swap` exchanges two of them.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from solver.backends import cuda
from solver.backends.cpu_gather import CpuGatherOps
from solver.backends.cpu_ops import CpuOps
from solver.backends.ops import (
    SORTED_FIELDS,
    HeldArrays,
    NewRows,
    OpsSetup,
    StepperOps,
    initial_values,
    row_specs,
)
from solver.backends.passes import Correction, NeighbourList, Particles, ShiftingGradients

BACKENDS = (CpuOps, cuda.CudaOps, CpuGatherOps)

#: What every setup holds: the state, the rates and the predictor-corrector's buffers.
BASE = {"position", "velocity", "mass", "density", "pressure", "sound", "pressure_term",
        "ids", "kind", "acceleration", "xsph", "x_half", "v_half", "x0", "v0"}


def interface_methods():
    return {name: member for name, member in vars(StepperOps).items()
            if inspect.isfunction(member) and not name.startswith("_")}


def test_the_interface_documents_every_method():
    methods = interface_methods()
    assert len(methods) >= 30
    undocumented = [name for name, member in methods.items() if not inspect.getdoc(member)]
    assert not undocumented


@pytest.mark.parametrize("ops", BACKENDS, ids=lambda c: c.__name__)
def test_each_backend_implements_the_interface_with_its_signatures(ops):
    for name, member in interface_methods().items():
        assert hasattr(ops, name), f"{ops.__name__} lacks {name}"
        assert inspect.signature(getattr(ops, name)) == inspect.signature(member), name
    assert isinstance(ops.fuses_continuity, bool)


def setup(dimension=2, dtype=np.float64, shifting=False, continuity=False, corrected=False):
    """An :class:`OpsSetup` with the switches given (the grid is not read here)."""
    return OpsSetup(dimension, dtype, None, 0.3, 8, np.zeros(dimension), np.ones(dimension),
                    np.zeros(dimension, dtype=bool), shifting, continuity, corrected)


@pytest.mark.parametrize(("switches", "extra"), [
    ({}, set()),
    ({"shifting": True}, {"grad_c"}),
    ({"continuity": True}, {"drho", "rho_n"}),
    ({"continuity": True, "corrected": True}, {"drho", "rho_n", "corr_matrix",
                                               "corr_complete"}),
    ({"continuity": True, "corrected": True, "shifting": True},
     {"drho", "rho_n", "corr_matrix", "corr_complete", "shift_grad_c", "grad_v",
      "grad_rho"}),
])
def test_row_specs_hold_what_the_scheme_needs(switches, extra):
    specs = row_specs(setup(**switches))
    assert set(specs) == BASE | extra


@pytest.mark.parametrize("dimension", [2, 3])
def test_row_specs_shapes_and_dtypes(dimension):
    specs = row_specs(setup(dimension, np.float32, shifting=True, continuity=True,
                            corrected=True))
    for name in ("position", "velocity", "acceleration", "xsph", "x_half", "v_half", "x0",
                 "v0"):
        assert specs[name] == ((dimension,), np.dtype(np.float32)), name
    for name in ("mass", "density", "pressure", "sound", "pressure_term", "drho", "rho_n",
                 "corr_complete"):
        assert specs[name] == ((), np.dtype(np.float32)), name
    # the correction's blocks are 3x3 (and its gradients 3-vectors) in 2D too
    for name, tail in (("corr_matrix", (3, 3)), ("grad_v", (3, 3)), ("shift_grad_c", (3,)),
                       ("grad_rho", (3,))):
        assert specs[name] == (tail, np.dtype(np.float32)), name
    assert specs["ids"] == ((), np.dtype(np.int64))
    assert specs["kind"] == ((), np.dtype(np.int8))


def test_the_sorted_fields_are_the_rows_a_backend_is_given():
    """A sort permutes exactly what :class:`NewRows` carries: the state."""
    assert set(SORTED_FIELDS) == set(NewRows._fields)
    assert set(SORTED_FIELDS) <= set(row_specs(setup()))


def new_rows(n=3, dim=2):
    x = np.arange(n * dim, dtype=np.float64).reshape(n, dim) / 10
    return NewRows(np.arange(n) + 10, np.zeros(n, dtype=np.int64), x, -x,
                   np.full(n, 2.0), np.full(n, 1000.0), np.arange(n, dtype=float),
                   np.arange(n) / 1e6, np.full(n, 10.0))


def test_initial_values_cast_the_rows_and_zero_the_rest():
    rows = new_rows()
    specs = row_specs(setup(dtype=np.float32, continuity=True))
    values = initial_values(rows, specs)
    assert set(values) == set(specs)
    for name, (tail, dtype) in specs.items():
        assert values[name].shape == (3,) + tail and values[name].dtype == dtype, name
        assert values[name].flags.c_contiguous, name
        if name in NewRows._fields:
            np.testing.assert_array_equal(values[name],
                                          np.asarray(getattr(rows, name)).astype(dtype))
        else:
            assert not np.any(values[name]), name
    assert values["kind"].dtype == np.int8 and values["ids"][0] == 10


def test_initial_values_never_share_the_callers_arrays():
    """Rows already of the held dtype and layout are copied too: a backend steps its
    arrays in place, and a caller's NewRows must not move with them."""
    rows = new_rows()
    values = initial_values(rows, row_specs(setup()))
    for name in NewRows._fields:
        assert not np.shares_memory(values[name], np.asarray(getattr(rows, name))), name


def test_initial_values_take_flat_rows_of_vectors():
    """One particle given as flat vectors gets its (1, dim) rows."""
    rows = NewRows(np.array([7]), np.array([0]), np.array([0.5, 0.25]), np.array([1.0, 2.0]),
                   *(np.array([v]) for v in (1.0, 1000.0, 0.0, 0.0, 10.0)))
    values = initial_values(rows, row_specs(setup()))
    np.testing.assert_array_equal(values["position"], [[0.5, 0.25]])
    np.testing.assert_array_equal(values["velocity"], [[1.0, 2.0]])


class Held(HeldArrays):
    """The arrays a backend holds, by name (a stand-in for one)."""

    def __init__(self, n=4, dim=2):
        specs = row_specs(setup(dim, continuity=True, corrected=True, shifting=True))
        for name, values in initial_values(new_rows(n, dim), specs).items():
            setattr(self, name, values)
        self.nbr, self.count = np.zeros((n, 5), dtype=np.int32), np.zeros(n, dtype=np.int32)
        self._box = (np.array([True, False]), np.array([1.0, 2.0]))


def test_records_are_built_from_the_current_arrays():
    held = Held()
    particles = held.particles(held.x_half, held.v_half)
    assert isinstance(particles, Particles)
    assert particles.position is held.x_half and particles.velocity is held.v_half
    for name in ("mass", "density", "pressure", "sound", "kind", "pressure_term"):
        assert getattr(particles, name) is getattr(held, name), name
    nl = held.neighbour_record()
    assert isinstance(nl, NeighbourList)
    assert nl.nbr is held.nbr and nl.count is held.count
    assert nl.periodic is held._box[0] and nl.length is held._box[1]
    assert held.correction_record() == Correction(held.corr_matrix, held.corr_complete)
    gradients = held.gradients_record()
    assert isinstance(gradients, ShiftingGradients)
    assert gradients.grad_c is held.shift_grad_c and gradients.grad_rho is held.grad_rho


def test_swap_exchanges_two_arrays_and_the_records_follow():
    held = Held()
    density, rho_n = held.density, held.rho_n
    held.swap("density", "rho_n")
    assert held.density is rho_n and held.rho_n is density
    assert held.particles(held.position, held.velocity).density is rho_n
    held.swap("density", "rho_n")
    assert held.density is density
