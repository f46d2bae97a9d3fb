"""The public API, declared once (issue 28): the :func:`public` decorator, as MetPy's
``exporter``.

A function or class of the toolkit is made public where it is defined::

    @public(accessor="dataset", fields=("vgt_valid",))
    def velocity_gradient(ds, ...):

and that one declaration feeds

- ``flowstruct.__all__`` and the package's names (and each subpackage's ``__all__``):
  :func:`names`;
- the ``ds.flowstruct`` accessor (:mod:`flowstruct.accessor`): ``accessor`` says how the
  method passes the Dataset (:data:`ACCESSOR_KINDS`);
- the derived fields of ``export-vtk`` (:data:`flowstruct.export.vtk.DERIVED_FIELDS`):
  ``fields``, the point data the function gives.

This module imports nothing of the package, so every module can use it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

#: How ``ds.flowstruct.<name>(...)`` calls the function ``f`` of its name:
#: ``"dataset"``: ``f(ds, ...)``; ``"after"``: ``f(x, ds, ...)`` (the Dataset second, after
#: the tensor or the points); ``"tensor"``: ``f(A, ...)`` with ``A`` given or this Dataset's
#: VGT (:func:`flowstruct.velocity_gradient` with the keywords ``f`` does not take);
#: ``"invariants"``: ``f(ds.flowstruct.invariants(A, ...))``.
ACCESSOR_KINDS = ("dataset", "after", "tensor", "invariants")


class Public(NamedTuple):
    """One public name: the object, its module, how the accessor calls it (None: no
    accessor method) and the ``export-vtk`` fields it gives."""

    obj: Any
    module: str
    accessor: str | None
    fields: tuple


#: Every public name, in the order of declaration (the order modules are imported).
PUBLIC: dict[str, Public] = {}


def public(obj=None, *, accessor=None, fields=()):
    """Declare ``obj`` (a function or class) public; usable bare (``@public``) or with
    keywords. Returns ``obj`` unchanged.

    Parameters
    ----------
    accessor : {"dataset", "after", "tensor", "invariants"}, optional
        Also a method of the ``ds.flowstruct`` accessor (:data:`ACCESSOR_KINDS`).
    fields : tuple of str
        The derived point data of ``export-vtk`` that this function gives.
    """
    if accessor is not None and accessor not in ACCESSOR_KINDS:
        raise ValueError(f"accessor must be one of {ACCESSOR_KINDS}, got {accessor!r}")

    def declare(target):
        name = target.__name__
        if name in PUBLIC and PUBLIC[name].obj is not target:
            raise ValueError(f"public name {name!r} declared twice "
                             f"({PUBLIC[name].module} and {target.__module__})")
        PUBLIC[name] = Public(target, target.__module__, accessor, tuple(fields))
        return target

    return declare if obj is None else declare(obj)


def names(package="flowstruct"):
    """The public names declared in ``package`` (a dotted module prefix), in order."""
    return [name for name, p in PUBLIC.items()
            if p.module == package or p.module.startswith(package + ".")]


def objects(package="flowstruct"):
    """``{name: object}`` of :func:`names` (for a package's namespace)."""
    return {name: PUBLIC[name].obj for name in names(package)}


def accessor_methods():
    """``{name: (function, kind)}`` of the names with an accessor method."""
    return {name: (p.obj, p.accessor) for name, p in PUBLIC.items() if p.accessor}


def fields():
    """The derived ``export-vtk`` fields, in order, each from the function that gives it."""
    return tuple(f for p in PUBLIC.values() for f in p.fields)
