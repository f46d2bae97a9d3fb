"""The CPU backend's :class:`~solver.backends.ops.StepperOps`: host arrays and the shells of
:mod:`solver.backends.cpu`.

The loops visit only the rows that can change (:mod:`solver.backends.cpu`): at each list
build the backend lists its fluid rows, its moving rows and the wall rows that have fluid
within reach (:meth:`CpuOps._set_rows`), and a sort copies the state into the scratch
buffers, whose boundary rows the integration then never writes.

The paper and delta schemes' passes visit each fluid pair once, from a half list; the delta
scheme's force pass sums the density rate in the same sweep (``fuses_continuity``).
Shifting's concentration gradient and the corrected scheme gather over the whole list.
"""

from __future__ import annotations

import numpy as np

from ..core.neighbours import build_cells, neighbour_list
from ..core.schema import KIND_BOUNDARY, KIND_FLUID
from . import cpu
from .ops import SORTED_FIELDS, HeldArrays, initial_values, row_specs
from .passes import Rates


class CpuOps(HeldArrays):
    """:class:`~solver.backends.ops.StepperOps` on host arrays.

    Parameters
    ----------
    setup : solver.backends.ops.OpsSetup
    rows : solver.backends.ops.NewRows
        The initial particles.
    """

    fuses_continuity = True
    device_name = "CPU"

    def __init__(self, setup, rows):
        self.setup = setup
        self.grid = setup.grid
        self._box = (setup.grid.periodic, setup.grid.length)
        self.capacity = setup.capacity
        self.half_list = not (setup.corrected or setup.shifting)
        self._specs = row_specs(setup)
        for name, values in initial_values(rows, self._specs).items():
            setattr(self, name, values)
        self.nbr = self.count = self.list_origin = self.pair_blocks = None
        self._no_rate = np.zeros(0, dtype=setup.dtype)  # drho of a force pass without it

    # ---- memory ----------------------------------------------------------------------------
    def grow(self, rows):
        for name, values in initial_values(rows, self._specs).items():
            setattr(self, name, np.ascontiguousarray(np.concatenate([getattr(self, name),
                                                                     values])))

    def load_gravity(self, gravity):
        return gravity

    def host_ids(self):
        return self.ids

    def host_kind(self):
        return self.kind

    def set_kind(self, rows, kind):
        self.kind[rows] = kind

    def to_host(self, array):
        return np.asarray(array)

    def positions_of(self, rows):
        return self.position[rows].astype(np.float64)

    def memory_info(self):
        return None

    # ---- the neighbour list and the storage order --------------------------------------------
    def sort_by_cell(self, canonical):
        """The state in cell order (:meth:`StepperOps.sort_by_cell`); the scratch buffers
        get a copy of it, since the integration loops write only the moving rows, so the
        boundary rows of every buffer must be the state's (:meth:`_set_rows`)."""
        position, by_id = self.position, None
        if canonical:
            by_id = np.argsort(self.ids, kind="stable")
            position = position[by_id]
        _, order, _ = build_cells(position, self.grid)
        if by_id is not None:
            order = by_id[order]
        sorted_ = cpu.permute(order, *(getattr(self, name) for name in SORTED_FIELDS))
        for name, values in zip(SORTED_FIELDS, sorted_):
            setattr(self, name, values)
        for buffer in (self.x_half, self.x0):
            buffer[...] = self.position
        for buffer in (self.v_half, self.v0):
            buffer[...] = self.velocity

    def neighbours(self, x):
        *_, self.nbr, self.count, self.capacity = neighbour_list(
            x, self.kind, self.grid, self.setup.list_radius, self.capacity, out=self.nbr,
            half=self.half_list)
        self.list_origin = x.copy()
        self._set_rows()

    def _set_rows(self):
        """The rows the loops visit until the next list build (kinds change only with a
        rebuild): fluid rows (pair passes, gravity, |v|max), moving rows (integration;
        boundary rows stay as :meth:`sort_by_cell` left them in every buffer) and the wall
        rows that list some fluid. The first wall pass after a build visits every wall
        row, so a wall that lost its fluid takes the background state, which it then keeps
        (:mod:`solver.backends.cpu`)."""
        kind = self.kind
        self.fluid_rows = np.flatnonzero(kind == KIND_FLUID)
        # the symmetric passes' scratch (solver.backends.cpu.PairBlocks), a row per fluid row
        fused = self.setup.continuity and not self.setup.corrected
        self.pair_blocks = cpu.pair_blocks(self.fluid_rows, kind.size, self.setup.dimension,
                                           self.setup.dtype, reuse=self.pair_blocks,
                                           continuity=fused)
        self.moving_rows = np.flatnonzero(kind != KIND_BOUNDARY)
        walls = kind == KIND_BOUNDARY
        self.wall_rows = np.flatnonzero(walls)
        self.active_wall_rows = np.flatnonzero(walls & (self.count > 0))

    def max_displacement(self, x):
        return cpu.max_displacement(self.list_origin, x, self.kind, self.grid.periodic,
                                    self.grid.length, self.moving_rows)

    def pair_count(self, x, h):
        """:meth:`StepperOps.pair_count`; a half list holds each fluid pair once."""
        rows, dim = self.fluid_rows, self.setup.dimension
        listed = np.arange(self.nbr.shape[1] - 1)[None, :] < self.count[rows, None]
        nbr = np.where(listed, self.nbr[rows, :-1], rows[:, None])  # unlisted: the row
        d = x[nbr] - x[rows, None, :]
        periodic, length = self.grid.periodic[:dim], self.grid.length[:dim]
        span = np.where(periodic, length, 1.0)
        d = np.where(periodic, d - span * np.floor(d / span + 0.5), d)
        return int(np.count_nonzero(listed & (np.sum(d * d, axis=-1) < 4.0 * h * h)))

    # ---- the passes of the right-hand side ---------------------------------------------------
    def summation_density(self, x, v, terms):
        cpu.density_pass(self.particles(x, v), terms.fluid, terms.kernel,
                         self.neighbour_record(), self.pair_blocks, self.fluid_rows)

    def equation_of_state(self, x, v, terms):
        cpu.equation_of_state_pass(self.particles(x, v), terms.fluid)

    def walls(self, x, v, terms):
        cpu.wall_pass(self.particles(x, v), terms.fluid, terms.kernel,
                      self.neighbour_record(), self.wall_rows)
        self.wall_rows = self.active_wall_rows

    def continuity(self, x, v, terms):
        cpu.continuity_pass(self.particles(x, v), terms.fluid, terms.kernel, terms.diffusion,
                            self.neighbour_record(), self.drho)

    def correction(self, x, v, terms):
        cpu.correction_pass(self.particles(x, v), terms.kernel, self.neighbour_record(),
                            self.correction_record())

    def forces(self, x, v, terms):
        drho = self.drho if terms.continuity.enabled else self._no_rate
        cpu.force_pass(self.particles(x, v), terms.kernel, terms.pair, terms.continuity,
                       self.neighbour_record(), self.pair_blocks,
                       (self.acceleration, self.xsph, drho), self.fluid_rows)

    def corrected_forces(self, x, v, terms):
        cpu.corrected_force_pass(self.particles(x, v), terms.fluid, terms.kernel, terms.pair,
                                 self.neighbour_record(), self.correction_record(),
                                 Rates(self.acceleration, self.drho, self.xsph))

    def add_gravity(self, terms):
        cpu.add_gravity(self.acceleration, self.kind, terms.fluid.gravity, self.fluid_rows)

    def tracers(self, x, v, terms):
        cpu.tracer_velocity_pass(self.particles(x, v), terms.kernel, self.neighbour_record(),
                                 self.xsph)

    def concentration_gradient(self, x, v, terms):
        cpu.concentration_gradient(self.particles(x, v), terms.kernel,
                                   self.neighbour_record(), self.grad_c)

    def shifting_gradients(self, x, v, terms):
        cpu.shifting_gradients_pass(self.particles(x, v), terms.kernel,
                                    self.neighbour_record(), self.correction_record(),
                                    self.gradients_record())

    # ---- the predictor-corrector's updates and checks ----------------------------------------
    def advance(self, x, v, dt, out):
        cpu.advance(x, v, self.acceleration, self.xsph, self.kind, dt, out, self.moving_rows)

    def extrapolate(self, x, v, half, out):
        cpu.extrapolate(x, v, *half, self.kind, *out, self.moving_rows)

    def advance_density(self, rho, drho, dt, out):
        cpu.advance_density(rho, drho, self.kind, dt, out)

    def shift(self, x, d):
        cpu.apply_shifting(x, self.grad_c, self.kind, d)

    def shift_corrected(self, state, d, cap):
        cpu.apply_corrected_shifting(state, self.gradients_record(), self.kind, d, cap)

    def wrap_and_check(self, x):
        s = self.setup
        return cpu.wrap_and_check(x, self.kind, s.lower, s.upper, s.periodic,
                                  self.moving_rows)

    def step_limits(self, v):
        return cpu.step_limits(v, self.acceleration, self.kind, self.fluid_rows)

    def check_state(self, x, v):
        return (self.wrap_and_check(x), *self.step_limits(v))
