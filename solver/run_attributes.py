"""The global attributes of a run's history: the scene and the parameters a reader needs
to recompute SPH sums (data_schema.md, *Global attributes*)."""

from __future__ import annotations

import numpy as np

from . import __version__


def history_attributes(scene, stepper) -> dict:
    """Every physical and numerical parameter a reader needs to recompute SPH sums."""
    fl, nm = scene.fluid, scene.numerics
    attrs = {
        "scene": scene.name,
        "kernel": scene.kernel,
        "dimension": scene.dimension,
        "spacing": scene.spacing,
        "smoothing_length": stepper.kernel.h,
        "neighbours": scene.neighbours,
        "rho0": fl.rho0,
        "c_s": fl.c_s,
        "gamma": fl.gamma,
        "alpha": nm.alpha,
        "beta": nm.beta,
        "xsph_eps": nm.xsph_eps,
        "shifting": nm.shifting,
        "dt_mode": "fixed" if nm.dt is not None else "adaptive",
        "kernel_gradient_moment": stepper.gradient_moment,
        "viscosity": fl.viscosity,
        "background_pressure": fl.background_pressure,
        "clamp_negative_pressure": fl.clamp_negative_pressure,
        "periodic": np.asarray(scene.domain.periodic, dtype=np.int8),
        "domain_lower": np.asarray(scene.domain.lower, dtype=np.float64),
        "domain_upper": np.asarray(scene.domain.upper, dtype=np.float64),
        "precision": nm.precision,
        "output_precision": output_precision(scene),
        "code_version": __version__,
        "scene_toml": scene.toml_text,
    }
    if scene.gravity is not None:
        attrs["gravity"] = np.asarray(scene.gravity, dtype=np.float64)
        attrs["gravity_ramp_time"] = float(nm.gravity_ramp_time)
    return attrs


def output_precision(scene):
    """The stored fields' precision: float32 if the run or ``output.precision`` is."""
    if "float32" in (scene.numerics.precision, scene.output.precision):
        return "float32"
    return "float64"
