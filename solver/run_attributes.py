"""The global attributes of a run's history (data_schema.md, *Global attributes*), derived
from the schema's attribute table (:data:`solver.core.schema.PARAMETER_ATTRIBUTES`) and
the scene.

An attribute with a ``scene_key`` records that key's value (:func:`solver.scene.record.
value_of`), so a scene key gets into the history by one entry in the table; the few that
the run computes (the smoothing length, the time-step mode, ...) are :data:`DERIVED`.
The ``resume_*`` state is written with every frame instead
(:func:`solver.resume.state_attributes`).
"""

from __future__ import annotations

import numpy as np

from . import __version__
from .core.schema import PARAMETER_ATTRIBUTES
from .scene.record import full_toml, value_of


def output_precision(scene) -> str:
    """The stored fields' precision: float32 if the run or ``output.precision`` is."""
    if "float32" in (scene.numerics.precision, scene.output.precision):
        return "float32"
    return "float64"


#: The attributes the run computes, by name: ``value(scene, stepper)``. Those with a
#: ``scene_key`` in the table are the key's value as it acts (``max_steps`` 0 for none:
#: a resumed run may lift the cap, and an attribute can be replaced but not removed).
DERIVED = {
    "scene": lambda scene, stepper: scene.name,
    "smoothing_length": lambda scene, stepper: stepper.kernel.h,
    "kernel_gradient_moment": lambda scene, stepper: stepper.gradient_moment,
    "dt_mode": lambda scene, stepper: "fixed" if scene.numerics.dt is not None else "adaptive",
    "output_precision": lambda scene, stepper: output_precision(scene),
    "max_steps": lambda scene, stepper: scene.numerics.max_steps or 0,
    "code_version": lambda scene, stepper: __version__,
    "scene_toml": lambda scene, stepper: scene.toml_text,
    "scene_full_toml": lambda scene, stepper: full_toml(scene),
}


def stored(spec, value):
    """A scene value as the attribute ``spec`` stores it: vectors as float64 arrays, flags
    per axis as int8 arrays, numbers as float, the rest (str, int, bool) as it is."""
    if value is None:
        return None
    if spec.type == "float array":
        return np.asarray(value, dtype=np.float64)
    if spec.type == "int array":
        return np.asarray(value, dtype=np.int8)
    if spec.type == "float":
        return float(value)
    return value


def history_attributes(scene, stepper) -> dict:
    """Every physical and numerical parameter a reader needs to recompute SPH sums, and
    every scene key: one entry per attribute of the table that records the scene or is
    :data:`DERIVED`, in the table's order; a key without a value (an absent table, an
    optional key unset) gives no attribute."""
    attrs = {}
    for spec in PARAMETER_ATTRIBUTES:
        if spec.name in DERIVED:
            value = DERIVED[spec.name](scene, stepper)
        elif spec.scene_key is not None:
            value = stored(spec, value_of(scene, spec.scene_key))
        else:
            continue
        if value is not None:
            attrs[spec.name] = value
    return attrs
