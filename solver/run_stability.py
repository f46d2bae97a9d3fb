"""When a run is going wrong: the density check that stops it (:class:`DensityCheck`)
and the Mach-number warning (:func:`mach_warning`). A stepper that goes unstable raises
:class:`~solver.integrator.SimulationError` itself; the loop (:mod:`solver.run_loop`)
then writes the last good state."""

from __future__ import annotations

import math

import numpy as np

from .integrator import SimulationError


class DensityCheck:
    """Stop a run whose fluid density leaves ``numerics.max_density_deviation``
    (docs/method.md §1: weak compressibility holds while |rho/rho0 - 1| stays small).

    Under summation density (the paper's scheme) only compression counts: eq. 24 drops at
    a free surface, where a particle misses neighbours, by up to ~40% with no
    compressibility error at all, while a too small c_s shows as compression (the Tait
    pressure pushes back only as rho grows). A scheme that carries its density (continuity:
    "delta", "corrected") has no such deficit, so there expansion counts too: a falling jet
    under the clamped pressure stretches to rho/rho0 ~ 0.7 before it breaks through a wall.
    """

    def __init__(self, scene):
        self.rho0 = scene.fluid.rho0
        self.c_s = scene.fluid.c_s
        self.carried = scene.numerics.scheme != "paper"
        bound = scene.numerics.max_density_deviation
        self.bound = bound if bound and math.isfinite(bound) else None
        self.largest = 0.0

    def __call__(self, rho, stepper, frame) -> None:
        if rho.size == 0:
            return
        compression = float(np.max(rho)) / self.rho0 - 1.0
        expansion = 1.0 - float(np.min(rho)) / self.rho0 if self.carried else 0.0
        deviation = max(compression, expansion)
        self.largest = max(self.largest, deviation)
        if self.bound is None or not deviation > self.bound:
            return
        where = f"at t = {stepper.time:.6g} s (frame {frame})"
        switch_off = "numerics.max_density_deviation = 0 to switch this check off"
        if compression >= expansion:
            message = (
                f"fluid density rho/rho0 - 1 reached {compression:.3g} {where}, above "
                f"numerics.max_density_deviation = {self.bound:g}: c_s = {self.c_s:g} m/s is "
                f"too small for this flow's speeds (|v|max = {stepper.vmax:.3g} m/s) and "
                "pressures; expected fluid.c_s of at least 10 x the largest speed "
                f"(sqrt(2 g H) for a column of height H), or {switch_off}")
        else:
            message = (
                f"fluid density rho/rho0 fell to {1.0 - expansion:.3g} {where}, below 1 - "
                f"numerics.max_density_deviation = {1.0 - self.bound:g}: the density that "
                f"numerics.scheme = \"{stepper.scheme}\" carries (continuity) has drifted "
                "where the flow stretches at a free surface (a falling jet, a thin tongue); "
                f"expected numerics.scheme = \"paper\" (summation density) here, or {switch_off}")
        raise SimulationError(message, stepper.step_count, stepper.time)


def mach_warning(c_s, stepper) -> str:
    """The warning when the flow passes Mach 0.1 (|v|max > c_s / 10, to 0.1%), or "":
    weakly compressible SPH keeps density errors ~ Mach^2 small only below it
    (docs/method.md §1)."""
    vmax = stepper.vmax
    # A scene designed at exactly c_s = 10 U (taylor_green_2d) must not warn for the
    # round-off of its initial field.
    if not vmax > 0.1 * c_s * (1.0 + 1e-3):
        return ""
    return (f"|v|max = {vmax:.3g} m/s exceeds c_s / 10 = {0.1 * c_s:.3g} m/s "
            f"(Mach {vmax / c_s:.2g}) at t = {stepper.time:.6g} s: density errors "
            "grow as Mach^2; expected fluid.c_s >= 10 x the largest speed")
