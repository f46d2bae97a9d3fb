"""The periodic domain of a PySPH run, which its output files do not record.

PySPH 1.0b2 declares a periodic box in the problem's ``create_domain()``, as a
``pysph.base.nnps.DomainManager(xmin=..., xmax=..., periodic_in_x=True, ...)``; its output
keeps none of it: an HDF5 or ``.npz`` file's ``solver_data`` holds only ``t``, ``dt`` and
``count``, the ``.info`` file the command line and whether the run completed, and the
``.log`` the kernel, the neighbour search and the equations (``pysph.solver.solver`` and
``pysph.solver.application``). So :func:`flowstruct.open_pysph` takes the box as
``domain=``: the same keywords as that ``DomainManager`` (a dict), or the
``DomainManager`` itself. It becomes the ``periodic``, ``domain_lower`` and
``domain_upper`` attributes of ``data_schema.md``, which the VGT's neighbour search and
every other separation use (:mod:`flowstruct.gradients.periodic`).
"""

from __future__ import annotations

import numpy as np

#: DomainManager's keywords that flowstruct uses, per axis.
_BOUNDS = (("xmin", "xmax"), ("ymin", "ymax"), ("zmin", "zmax"))
_PERIODIC = ("periodic_in_x", "periodic_in_y", "periodic_in_z")
#: DomainManager's keywords that flowstruct cannot represent when true.
_UNSUPPORTED = ("mirror_in_x", "mirror_in_y", "mirror_in_z")
#: The others, which do not change the geometry (ghost properties, device, layers).
_IGNORED = ("props", "backend", "n_layers", "dim")


def _as_mapping(domain):
    """The keywords of a dict, or of a PySPH DomainManager (its ``manager`` holds them)."""
    if isinstance(domain, dict):
        return dict(domain)
    source = getattr(domain, "manager", domain)
    keys = [k for pair in _BOUNDS for k in pair] + list(_PERIODIC) + list(_UNSUPPORTED)
    found = {k: getattr(source, k) for k in keys if hasattr(source, k)}
    if not found:
        raise TypeError(f"domain={domain!r}: expected a dict of PySPH DomainManager keywords "
                        "(xmin, xmax, ..., periodic_in_x, ...) or a DomainManager")
    return found


def _bound(values, key):
    value = values.get(key)
    if value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"domain[{key!r}] = {value!r}: expected a number") from None
    if not np.isfinite(number):
        raise ValueError(f"domain[{key!r}] = {value!r}: expected a finite number")
    return number


def domain_attributes(domain, dimension, lower_data, upper_data):
    """``{"periodic", "domain_lower", "domain_upper"}`` attributes from ``domain``.

    ``domain``: DomainManager keywords (dict) or a DomainManager. A periodic axis needs
    both its bounds, ``min < max``; a non-periodic axis without bounds takes the first
    frame's particle extent (``lower_data``, ``upper_data``), as the VGT's grid does.
    Bounds of an axis the run has not (z in 2D) are ignored. Raises ValueError naming the
    keyword for anything else (unknown keywords, periodicity on an axis the run has not,
    mirror boundaries, a bound that is not a finite number).
    """
    values = _as_mapping(domain)
    known = {k for pair in _BOUNDS for k in pair} | set(_PERIODIC) | set(_UNSUPPORTED) \
        | set(_IGNORED)
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"domain: unknown keyword(s) {unknown}; expected PySPH "
                         f"DomainManager's {sorted(known - set(_IGNORED))}")
    mirrored = [k for k in _UNSUPPORTED if values.get(k)]
    if mirrored:
        raise ValueError(f"domain: {mirrored} (PySPH's mirror boundaries) cannot be "
                         "represented in flowstruct; only periodic axes can")
    periodic = np.zeros(dimension, dtype=np.int8)
    lower = np.asarray(lower_data, dtype=np.float64).copy()
    upper = np.asarray(upper_data, dtype=np.float64).copy()
    for axis, ((lo_key, hi_key), flag) in enumerate(zip(_BOUNDS, _PERIODIC)):
        wraps = bool(values.get(flag, False))
        if axis >= dimension:  # its bounds are ignored (a DomainManager has zmin = zmax = 0)
            if wraps:
                raise ValueError(f"domain[{flag!r}] is true in a {dimension}D run")
            continue
        lo, hi = _bound(values, lo_key), _bound(values, hi_key)
        if wraps and (lo is None or hi is None):
            raise ValueError(f"domain[{flag!r}] is true but {lo_key!r} and {hi_key!r} are not "
                             "both given: the period is their difference")
        if lo is not None and hi is not None and not lo < hi:
            raise ValueError(f"domain: {lo_key} = {lo:g} is not below {hi_key} = {hi:g}")
        periodic[axis] = wraps
        lower[axis] = lower[axis] if lo is None else lo
        upper[axis] = upper[axis] if hi is None else hi
    return {"periodic": periodic, "domain_lower": lower, "domain_upper": upper}
