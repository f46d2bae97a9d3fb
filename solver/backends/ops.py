"""The interface between the stepper and a backend: what a backend does with particle arrays.

:class:`solver.integrator.Stepper` holds the method: the stages of one right-hand side
(density (24, 25), walls, forces (26), ...), the predictor-corrector of Monaghan (1989),
the time-step control and its checks (docs/method.md §1). It never touches a particle
array itself: it asks a backend, through the methods of :class:`StepperOps`, which both
backends implement with the same names and arguments:

- :class:`solver.backends.cpu_ops.CpuOps`: host (numpy) arrays, the numba-parallel shells
  of :mod:`solver.backends.cpu`;
- :class:`solver.backends.cuda.CudaOps`: device arrays and their growth, launches of
  :mod:`solver.backends.cuda_kernels`, and the few host copies a step needs.

The backend holds the memory: the particle state and its scratch buffers (by the names of
:func:`row_specs`), the neighbour list and whatever its loops need besides. The stepper
names an array by reading it from the backend (``ops.x_half``) and hands it back as an
argument, so the same stage runs on the step's state or on its predicted half step.

The records the passes take (:class:`PassTerms`: the fluid's, the kernel's, the scheme's
pair terms) are built by the stepper from the scene, once; :class:`OpsSetup` says what a
backend needs to know of the run, :class:`NewRows` carries particles to store (at
start-up and when particles are born during the run).

This module imports no backend and nothing of the stepper: the arrows run from the
stepper down to the backends, and from both backends down to this interface.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from .passes import Correction, NeighbourList, Particles, ShiftingGradients

#: The per-particle arrays a cell sort permutes (the state; the others are rates and
#: scratch, recomputed before they are read).
SORTED_FIELDS = ("position", "velocity", "mass", "kind", "ids", "density", "pressure",
                 "sound", "pressure_term")


class OpsSetup(NamedTuple):
    """What a backend needs to know of the run.

    ``dimension``, ``dtype`` (float32 or float64 storage); ``grid`` the cell grid of the
    Verlet list (:class:`solver.core.neighbours.CellGrid`), ``list_radius`` its reach
    (support + skin) and ``capacity`` its starting columns; ``lower``, ``upper`` and
    ``periodic`` (dim,) the domain; the scheme's switches: ``shifting`` (particle
    shifting), ``continuity`` (carried density: "delta" and "corrected") and
    ``corrected`` (kernel-gradient correction), which decide the arrays held
    (:func:`row_specs`).
    """

    dimension: int
    dtype: object
    grid: object
    list_radius: float
    capacity: int
    lower: object
    upper: object
    periodic: object
    shifting: bool
    continuity: bool
    corrected: bool


class PassTerms(NamedTuple):
    """The constant records of one right-hand side (:mod:`solver.backends.passes`):
    ``fluid`` (:class:`~solver.backends.passes.FluidTerms`, whose ``gravity`` is the array
    :meth:`StepperOps.load_gravity` returned), ``kernel``
    (:class:`~solver.backends.passes.KernelTerms`), ``pair`` (the scheme's
    :class:`~solver.backends.passes.PairTerms` or
    :class:`~solver.backends.passes.CorrectedTerms`), ``continuity``
    (:class:`~solver.backends.passes.ContinuityTerms`: the density rate a backend that
    fuses it sums in its force pass) and ``diffusion`` (``delta h c_s``; 0 without a
    carried density)."""

    fluid: object
    kernel: object
    pair: object
    continuity: object
    diffusion: float


class NewRows(NamedTuple):
    """Particles to store, host arrays of ``n`` rows: ``ids`` (int64), ``kind`` (int8),
    ``position`` and ``velocity`` (n, dim), ``mass``, ``density``, ``pressure``,
    ``pressure_term`` and ``sound`` (n,). Every other per-particle array starts at zero."""

    ids: object
    kind: object
    position: object
    velocity: object
    mass: object
    density: object
    pressure: object
    pressure_term: object
    sound: object


def row_specs(setup: OpsSetup) -> dict:
    """``name -> (trailing shape, dtype)`` of every per-particle array both backends hold.

    The state (:data:`SORTED_FIELDS`), the rates (``acceleration``, ``xsph``: the XSPH
    velocity, or a tracer's interpolated velocity), the predictor-corrector's buffers
    (``x_half``, ``v_half``: the half step; ``x0``, ``v0``: the corrected state before it
    is accepted), and what the scheme needs: ``grad_c`` (Fickian shifting's concentration
    gradient), ``drho`` and ``rho_n`` (the carried density's rate and ``rho^n``),
    ``corr_matrix`` and ``corr_complete`` (the correction ``L_a`` and its support flag)
    and, with shifting, ``shift_grad_c``, ``grad_v`` and ``grad_rho`` (the gradients the
    corrected shift moves the fields with)."""
    vec, sca, dtype = (setup.dimension,), (), np.dtype(setup.dtype)
    specs = {"position": (vec, dtype), "velocity": (vec, dtype), "mass": (sca, dtype),
             "density": (sca, dtype), "pressure": (sca, dtype), "sound": (sca, dtype),
             "pressure_term": (sca, dtype), "ids": (sca, np.dtype(np.int64)),
             "kind": (sca, np.dtype(np.int8)), "acceleration": (vec, dtype),
             "xsph": (vec, dtype), "x_half": (vec, dtype), "v_half": (vec, dtype),
             "x0": (vec, dtype), "v0": (vec, dtype)}
    if setup.shifting and not setup.corrected:
        specs["grad_c"] = (vec, dtype)
    if setup.continuity:
        specs.update(drho=(sca, dtype), rho_n=(sca, dtype))
    if setup.corrected:
        specs.update(corr_matrix=((3, 3), dtype), corr_complete=(sca, dtype))
        if setup.shifting:
            specs.update(shift_grad_c=((3,), dtype), grad_v=((3, 3), dtype),
                         grad_rho=((3,), dtype))
    return specs


def initial_values(rows: NewRows, specs: dict) -> dict:
    """Host values of ``rows`` for every array of ``specs``: the fields of ``rows`` (cast
    to the array's dtype), zeros for the others. Always new arrays: a backend writes into
    them, and the caller's rows must stay as they were."""
    n = np.asarray(rows.ids).size
    given = rows._asdict()
    values = {}
    for name, (tail, dtype) in specs.items():
        if name in given:
            values[name] = np.array(np.reshape(given[name], (n,) + tail), dtype=dtype,
                                    order="C", copy=True)
        else:
            values[name] = np.zeros((n,) + tail, dtype=dtype)
    return values


class HeldArrays:
    """What both backends do alike with the arrays they hold: the records of the passes,
    built from the current arrays (they swap between stages and steps), and :meth:`swap`.
    A backend sets ``_box``, the ``(periodic, length)`` arrays of the cell grid its loops
    read (host or device)."""

    def particles(self, x, v):
        return Particles(x, v, self.mass, self.density, self.pressure, self.sound, self.kind,
                         self.pressure_term)

    def neighbour_record(self):
        return NeighbourList(self.nbr, self.count, *self._box)

    def correction_record(self):
        return Correction(self.corr_matrix, self.corr_complete)

    def gradients_record(self):
        return ShiftingGradients(self.shift_grad_c, self.grad_v, self.grad_rho)

    def swap(self, a, b):
        va, vb = getattr(self, a), getattr(self, b)
        setattr(self, a, vb)
        setattr(self, b, va)


class StepperOps(Protocol):
    """What the stepper asks of a backend. ``x`` and ``v`` are arrays the backend holds
    (``ops.position``, ``ops.x_half``, ...), handed back to say which state a call reads.

    Attributes: the arrays of :func:`row_specs` by name; ``fuses_continuity`` (whether
    :meth:`forces` sums the carried density's rate itself, so the stepper runs no
    :meth:`continuity` stage); ``half_list`` (whether the fluid rows of the list hold each
    fluid pair once); ``capacity``, ``nbr`` and ``count`` (the Verlet list);
    ``device_name`` (str).
    """

    # ---- records -------------------------------------------------------------------------
    def particles(self, x, v):
        """The :class:`~solver.backends.passes.Particles` record of state ``(x, v)`` and
        the current density, pressure, sound speed, mass and kind."""

    def neighbour_record(self):
        """The :class:`~solver.backends.passes.NeighbourList` of the current list."""

    def correction_record(self):
        """The :class:`~solver.backends.passes.Correction` of ``corr_matrix``,
        ``corr_complete``."""

    def gradients_record(self):
        """The :class:`~solver.backends.passes.ShiftingGradients` of ``shift_grad_c``,
        ``grad_v``, ``grad_rho``."""

    # ---- memory ----------------------------------------------------------------------------
    def swap(self, a, b):
        """Exchange the arrays named ``a`` and ``b`` (a buffer becomes the state)."""

    def grow(self, rows):
        """Append the particles of :class:`NewRows` ``rows``; every other array gets zero
        rows. Storage rows of the old particles are unchanged."""

    def load_gravity(self, gravity):
        """Make the host vector ``gravity`` (3,) the one the passes read; returns that
        array (the host array itself, or its device copy), for ``FluidTerms.gravity``."""

    def host_ids(self):
        """Particle id of each storage row (a host array)."""

    def host_kind(self):
        """Particle kind of each storage row (a host array)."""

    def set_kind(self, rows, kind):
        """Change the kind of storage ``rows`` (host indices) to ``kind``."""

    def to_host(self, array):
        """A host array of the values of ``array`` (one of this backend's)."""

    def positions_of(self, rows):
        """Positions of storage ``rows`` (host indices), a float64 host array."""

    def memory_info(self):
        """``(free, total)`` device memory in bytes, or None (no device memory)."""

    # ---- the neighbour list and the storage order --------------------------------------------
    def sort_by_cell(self, canonical):
        """Permute the arrays of :data:`SORTED_FIELDS` into cell order; with ``canonical``
        id order within a cell (a function of the positions alone, solver.resume). The
        list is invalid afterwards."""

    def neighbours(self, x):
        """Build the Verlet list of positions ``x`` (growing its capacity as needed) and
        remember ``x`` as the list's origin."""

    def max_displacement(self, x):
        """The largest distance a moving particle moved from the list's origin to ``x``
        (periodic-aware; infinite if any coordinate is not finite)."""

    def pair_count(self, x, h):
        """Neighbour pairs within the support ``2 h`` that the list holds for fluid rows
        of state ``x``: the pair interactions one density or force pass evaluates."""

    # ---- the passes of the right-hand side (solver.backends.passes) ---------------------------
    def summation_density(self, x, v, terms):
        """Summation density (24) and Tait pressure (25) of the fluid."""

    def equation_of_state(self, x, v, terms):
        """Tait pressure (25) of the carried density."""

    def walls(self, x, v, terms):
        """Wall pressure and effective mass from the fluid (Adami et al. 2012)."""

    def continuity(self, x, v, terms):
        """The carried density's rate into ``drho``: continuity with delta-SPH diffusion
        (only where :attr:`fuses_continuity` is False)."""

    def correction(self, x, v, terms):
        """The kernel-gradient correction ``L_a`` and support flags ("corrected")."""

    def forces(self, x, v, terms):
        """Momentum (26) into ``acceleration``, XSPH into ``xsph``; with
        :attr:`fuses_continuity` and ``terms.continuity.enabled`` also ``drho``."""

    def corrected_forces(self, x, v, terms):
        """The "corrected" scheme's momentum and continuity, with XSPH, in one pass."""

    def add_gravity(self, terms):
        """``acceleration += terms.fluid.gravity`` for fluid."""

    def tracers(self, x, v, terms):
        """Tracer velocities (Shepard interpolation of the fluid's) into ``xsph``."""

    def concentration_gradient(self, x, v, terms):
        """Fickian shifting's ``grad C`` into ``grad_c``."""

    def shifting_gradients(self, x, v, terms):
        """The corrected shift's gradients of ``C``, ``v`` and ``rho``."""

    # ---- the predictor-corrector's updates and checks (integration_bodies) ------------------
    def advance(self, x, v, dt, out):
        """``out = (x_out, v_out)`` one explicit update of length ``dt`` from ``(x, v)``
        with the current ``acceleration`` and ``xsph``, by kind."""

    def extrapolate(self, x, v, half, out):
        """The corrector's last stage: ``out = 2 half - (x, v)`` (by kind)."""

    def advance_density(self, rho, drho, dt, out):
        """``out = rho + dt drho`` for fluid, ``rho`` for the other kinds."""

    def shift(self, x, d):
        """Fickian shifting of positions ``x``: ``x -= d grad_c`` (fluid)."""

    def shift_corrected(self, state, d, cap):
        """The corrected shift of ``state = (x, v, density)``: ``-d grad C`` at most
        ``cap`` long, velocity and density moved along to first order."""

    def wrap_and_check(self, x):
        """Wrap ``x`` on the periodic axes; the first escaped row, or -1."""

    def step_limits(self, v):
        """``(|v|max, |a|max, all finite)`` over the fluid of ``v`` and ``acceleration``."""

    def check_state(self, x, v):
        """:meth:`wrap_and_check` of ``x`` and :meth:`step_limits` of ``v`` in one go:
        ``(escaped row or -1, |v|max, |a|max, all finite)``."""
