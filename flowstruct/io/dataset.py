"""The presented Dataset of a particle history (``data_schema.md``): dims ``time``,
``particle`` and ``space``, its variables' attributes from :mod:`solver.core.schema`.

:func:`assemble` is the one place that lays it out, for every reader
(:mod:`flowstruct.io.netcdf`, :mod:`flowstruct.io.readers`) and for
:func:`flowstruct.from_arrays`.
"""

import numpy as np
import xarray as xr

from solver.core import schema


def variable_attrs(name, dimension):
    spec = schema.PRESENTED_BY_NAME[name]
    attrs = {"long_name": spec.long_name}
    units = spec.units_for(dimension)
    if units is not None:
        attrs["units"] = units
    if name == "kind":
        attrs["flag_values"] = np.array(schema.KIND_VALUES, dtype=np.int8)
        attrs["flag_meanings"] = " ".join(schema.KIND_NAMES)
    return attrs


def assemble(
    *, time, particle, position, velocity, density, pressure, mass, kind, parent, dimension, attrs,
    energy=None,
):
    """The one place that lays out the presented Dataset (for open_history and from_arrays).

    ``energy``: the energy budget by variable name, one value per frame, or None.
    """
    frame = (schema.TIME_DIM, schema.PARTICLE_DIM)
    vector = (schema.TIME_DIM, schema.PARTICLE_DIM, schema.SPACE_DIM)
    per_particle = (schema.PARTICLE_DIM,)
    data_vars = {
        "position": (vector, position, variable_attrs("position", dimension)),
        "velocity": (vector, velocity, variable_attrs("velocity", dimension)),
        "density": (frame, density, variable_attrs("density", dimension)),
        "pressure": (frame, pressure, variable_attrs("pressure", dimension)),
        "mass": (per_particle, mass, variable_attrs("mass", dimension)),
        "kind": (per_particle, kind, variable_attrs("kind", dimension)),
    }
    if parent is not None:
        data_vars["parent"] = (per_particle, parent, variable_attrs("parent", dimension))
    for name, values in (energy or {}).items():
        data_vars[name] = ((schema.TIME_DIM,), values, variable_attrs(name, dimension))
    coords = {
        schema.TIME_DIM: (
            schema.TIME_DIM, np.asarray(time, dtype=np.float64), variable_attrs("time", dimension)
        ),
        schema.PARTICLE_DIM: (
            schema.PARTICLE_DIM, np.asarray(particle, dtype=np.int64),
            variable_attrs("particle", dimension),
        ),
        schema.SPACE_DIM: (
            schema.SPACE_DIM, np.array(schema.COMPONENTS[:dimension]),
            variable_attrs("space", dimension),
        ),
    }
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)
