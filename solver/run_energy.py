"""The fluid's energy budget of a run's frames (data_schema.md, *Energy budget*)."""

from __future__ import annotations

import numpy as np

from .core.schema import ENERGY_VARIABLES


class EnergyBudget:
    """The fluid's energy budget of a frame (data_schema.md, *Energy budget*): kinetic
    ``sum 1/2 m |v|^2``, potential ``-sum m g . x`` and compressional ``sum m e(rho)``
    over the fluid particles, and ``dissipated_energy = E(first frame) - E``, E their sum.

    ``e`` is the specific internal energy of the Tait fluid, ``de = p / rho^2 drho`` from
    ``e(rho0) = 0``: for ``p = B ((rho/rho0)^gamma - 1) + p_bg``,
    ``e = B [(rho^(gamma-1)/rho0^gamma - 1/rho0)/(gamma-1) + 1/rho - 1/rho0]
    + p_bg (1/rho0 - 1/rho)``. With ``clamp_negative_pressure`` the pressure that acts is
    ``max(p, 0)``, which does no work below the density ``rho_c`` where ``p = 0``: there
    ``e = e(rho_c)``. Computed in float64 whatever the run's precision.
    """

    def __init__(self, rho0, tait_b, gamma, background, clamp, gravity, dimension):
        self.rho0, self.b, self.gamma = float(rho0), float(tait_b), float(gamma)
        self.background, self.dimension = float(background), int(dimension)
        self.gravity = None if gravity is None else np.asarray(gravity, np.float64)[:dimension]
        self.rho_floor = 0.0
        if clamp and self.background < self.b:  # p = 0 at rho_c; below it no work
            self.rho_floor = self.rho0 * (1.0 - self.background / self.b) ** (1.0 / self.gamma)
        self.reference = None  # E of the first frame

    @classmethod
    def of(cls, scene, stepper) -> EnergyBudget:
        fl = scene.fluid
        return cls(fl.rho0, stepper.tait_b, fl.gamma, fl.background_pressure,
                   fl.clamp_negative_pressure, stepper.full_gravity, scene.dimension)

    def specific_internal_energy(self, rho) -> np.ndarray:
        """``e(rho)`` [J kg-1] (class docstring), written in ``rho / rho0 - 1`` so that it
        keeps its digits near rho0, where it is second order in the compression."""
        rho = np.maximum(np.asarray(rho, dtype=np.float64), self.rho_floor)
        delta = rho / self.rho0 - 1.0
        g1 = self.gamma - 1.0
        log_ratio = np.log1p(delta)
        # (ratio^(gamma-1) - 1) / (gamma-1), -> log(ratio) as gamma -> 1
        power = np.expm1(g1 * log_ratio) / g1 if g1 != 0.0 else log_ratio
        inverse = -delta / (1.0 + delta)  # rho0/rho - 1
        return (self.b * (power + inverse) - self.background * inverse) / self.rho0

    def parts(self, mass, position, velocity, density) -> tuple[float, float, float]:
        """(kinetic, potential, compressional) of the particles given (the fluid's)."""
        mass = np.asarray(mass, dtype=np.float64)
        velocity = np.asarray(velocity, dtype=np.float64)
        kinetic = 0.5 * float(np.dot(mass, np.einsum("ij,ij->i", velocity, velocity)))
        potential = 0.0
        if self.gravity is not None:
            potential = -float(np.dot(mass, np.asarray(position, np.float64) @ self.gravity))
        compressional = float(np.dot(mass, self.specific_internal_energy(density)))
        return kinetic, potential, compressional

    def frame(self, mass, position, velocity, density) -> dict:
        """The budget of one frame by variable name; the first frame's total is the
        reference of ``dissipated_energy`` unless one was set (a resumed run's)."""
        kinetic, potential, compressional = self.parts(mass, position, velocity, density)
        total = kinetic + potential + compressional
        if self.reference is None:
            self.reference = total
        return dict(zip(ENERGY_VARIABLES,
                        (kinetic, potential, compressional, self.reference - total)))
