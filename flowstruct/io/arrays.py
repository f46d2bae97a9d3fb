"""A particle history built from in-memory arrays (:func:`from_arrays`), laid out as
:func:`flowstruct.open_history` presents a file (``data_schema.md``).
"""

import numpy as np

from solver.core import schema

from .dataset import assemble
from ..api import public


@public
def from_arrays(
    position,
    velocity,
    mass,
    density,
    smoothing_length,
    *,
    pressure=None,
    time=None,
    kind=None,
    particle=None,
    parent=None,
    kernel="wendland_c2",
    energy=None,
    **attrs,
):
    """Build a Dataset shaped like :func:`open_history`'s from in-memory arrays.

    Parameters
    ----------
    position, velocity : array_like, shape (particle, space) or (time, particle, space)
        One frame or many; ``space`` is 2 or 3 and sets the dimension.
    mass : array_like, shape (particle,), or scalar
        Particle masses [kg; kg m-1 in 2D]. A scalar is the mass of every particle.
    density : array_like, shape (particle,) or (time, particle)
        Density [kg m-3], one row per frame like ``position``.
    smoothing_length : float
        Smoothing length h [m] (stored as the ``smoothing_length`` attribute).
    pressure : array_like, shape like ``density``, optional
        Pressure [Pa]; NaN if not given.
    time : float or array_like, shape (time,), optional
        Frame times [s]; default 0 for one frame, 0, 1, 2, ... for many.
    kind : array_like of int, shape (particle,), optional
        Particle kinds (0 fluid, 1 boundary, 2 tracer); default all fluid.
    particle : array_like of int, shape (particle,), optional
        Particle ids; default 0 .. n-1.
    parent : array_like of int, shape (particle,), optional
        Parent particle id of each particle (a tracer's parent), -1 for none; stored as
        the ``parent`` variable like a history written with parents. Default: no
        ``parent`` variable.
    kernel : str, default "wendland_c2"
        Kernel name, stored as the ``kernel`` attribute.
    energy : mapping of str to array_like, shape (time,), optional
        The energy budget like a solver history's: every name of
        ``solver.core.schema.ENERGY_VARIABLES``, one value per frame [J; J m-1 in 2D].
        Default: none.
    **attrs
        Further global attributes (e.g. ``rho0=1000.0``), stored as given.

    Returns
    -------
    xarray.Dataset
        Same variables, coordinates and attribute names as :func:`open_history`;
        attrs ``kernel``, ``dimension``, ``smoothing_length`` and ``precision`` are set.
    """
    position, single_frame = _frames_of(position)
    n_time, n_particle, dimension = position.shape
    dtype = position.dtype if position.dtype.name in schema.PRECISIONS else np.dtype(np.float64)
    position = position.astype(dtype, copy=False)
    frames = {"dtype": dtype, "single_frame": single_frame}
    velocity = _per_frame("velocity", velocity, (n_time, n_particle, dimension), **frames)
    density = _per_frame("density", density, (n_time, n_particle), **frames)
    if pressure is None:
        pressure = np.full((n_time, n_particle), np.nan, dtype=dtype)
    else:
        pressure = _per_frame("pressure", pressure, (n_time, n_particle), **frames)
    # Checked in this order (as before the split): with several problems, the same first one.
    mass = _masses(mass, n_particle, dtype)
    time = _frame_times_given(time, n_time)
    kind = _kinds(kind, n_particle)
    particle = _particle_ids(particle, n_particle)
    parent = None if parent is None else _parents(parent, particle)
    energy = None if energy is None else _energy_given(energy, n_time)
    smoothing_length = np.asarray(smoothing_length, dtype=np.float64)
    if smoothing_length.ndim != 0 or not smoothing_length > 0:
        raise ValueError(f"smoothing_length must be one positive number, got {smoothing_length}")
    if "dimension" in attrs and int(attrs["dimension"]) != dimension:
        raise ValueError(
            f"dimension={attrs['dimension']!r} contradicts position, which has {dimension} components"
        )
    all_attrs = {
        "kernel": kernel,
        "dimension": dimension,
        "smoothing_length": float(smoothing_length),
        "precision": dtype.name,
    }
    all_attrs.update(attrs)
    return assemble(time=time, particle=particle, position=position, velocity=velocity,
                    density=density, pressure=pressure, mass=mass, kind=kind, parent=parent,
                    dimension=dimension, attrs=all_attrs, energy=energy)


def _energy_given(energy, n_time):
    """Every energy-budget series, float64, one value per frame."""
    if set(energy) != set(schema.ENERGY_VARIABLES):
        raise ValueError(f"energy must have exactly {schema.ENERGY_VARIABLES}, got {sorted(energy)}")
    out = {}
    for name in schema.ENERGY_VARIABLES:
        out[name] = np.atleast_1d(np.asarray(energy[name], dtype=np.float64))
        if out[name].shape != (n_time,):
            raise ValueError(f"energy[{name!r}] must have shape ({n_time},) (one per frame), "
                             f"got {out[name].shape}")
    return out


def _frames_of(position):
    """``position`` as (time, particle, space), and whether it was given as one frame."""
    position = np.asarray(position)
    if position.ndim not in (2, 3):
        raise ValueError(
            "position must have shape (particle, space) or (time, particle, space), "
            f"got {position.shape}"
        )
    single_frame = position.ndim == 2
    if single_frame:
        position = position[np.newaxis]
    dimension = position.shape[-1]
    if dimension not in (2, 3):
        raise ValueError(f"position: the last axis (space) must have length 2 or 3, got {dimension}")
    return position, single_frame


def _per_frame(name, values, shape, *, dtype, single_frame):
    """A per-frame array shaped like ``position`` (one frame given as one frame)."""
    array = np.asarray(values, dtype=dtype)
    if single_frame:
        array = array[np.newaxis]
    if array.shape != shape:
        expected = shape[1:] if single_frame else shape
        actual = array.shape[1:] if single_frame else array.shape
        raise ValueError(f"{name} must have shape {expected} like position, got {actual}")
    return array


def _masses(mass, n_particle, dtype):
    """One mass per particle (a scalar is every particle's)."""
    mass = np.asarray(mass, dtype=dtype)
    if mass.ndim == 0:
        mass = np.full(n_particle, mass, dtype=dtype)
    if mass.shape != (n_particle,):
        raise ValueError(f"mass must be a scalar or have shape ({n_particle},), got {mass.shape}")
    return mass


def _frame_times_given(time, n_time):
    """One time per frame; default 0, 1, 2, ..."""
    if time is None:
        time = np.arange(n_time, dtype=np.float64)
    time = np.atleast_1d(np.asarray(time, dtype=np.float64))
    if time.shape != (n_time,):
        raise ValueError(f"time must have shape ({n_time},) (one per frame), got {time.shape}")
    return time


def _kinds(kind, n_particle):
    """One kind code of the schema per particle; default all fluid."""
    if kind is None:
        kind = np.full(n_particle, schema.KIND_FLUID, dtype=np.int8)
    kind = np.asarray(kind, dtype=np.int8)
    if kind.shape != (n_particle,):
        raise ValueError(f"kind must have shape ({n_particle},), got {kind.shape}")
    unknown = sorted(set(np.unique(kind).tolist()) - set(schema.KIND_VALUES))
    if unknown:
        raise ValueError(f"kind has unknown code(s) {unknown}; valid codes are {schema.KIND_VALUES}")
    return kind


def _particle_ids(particle, n_particle):
    """``n_particle`` unique int64 ids; default 0 .. n-1."""
    if particle is None:
        particle = np.arange(n_particle, dtype=np.int64)
    particle = np.asarray(particle, dtype=np.int64)
    if particle.shape != (n_particle,) or np.unique(particle).size != n_particle:
        raise ValueError(f"particle must be {n_particle} unique ids, got shape {particle.shape}")
    return particle


def _parents(parent, particle):
    """Each particle's parent id (``schema.NO_PARENT``, -1, for none), among ``particle``."""
    n_particle = particle.size
    parent = np.asarray(parent)
    if parent.shape != (n_particle,) or not np.issubdtype(parent.dtype, np.integer):
        raise ValueError(f"parent must be {n_particle} integer ids (-1 for none), got "
                         f"shape {parent.shape} and dtype {parent.dtype}")
    parent = parent.astype(np.int64)
    unknown = np.setdiff1d(parent[parent != schema.NO_PARENT], particle)
    if unknown.size:
        raise ValueError(f"parent: id(s) {unknown[:10].tolist()} are not particle ids "
                         "(use -1 for no parent)")
    return parent
