"""The ``ds.flowstruct`` accessor: the toolkit's functions as methods of a history.

Importing :mod:`flowstruct` registers it, so that::

    A = ds.flowstruct.velocity_gradient()            # same as velocity_gradient(ds)
    A = ds.flowstruct.smooth_vgt(A, eps_A=0.5)
    inv = ds.flowstruct.invariants()                 # VGT, then eq. 17-20 invariants
    cls = ds.flowstruct.classify_flow()
    pdf = ds.flowstruct.qr_pdf(bins=100)             # Q-R PDF of the normalised VGT
    q = ds.flowstruct.q_criterion()                  # VGT, then Hunt et al.'s Q
    at = ds.isel(time=-1).flowstruct.velocity_gradient_at(points)   # passive tracers
    ftle = ds.flowstruct.ftle_field(0.0, 1.0)        # FTLE of the particles' flow map

The methods are made from the public declarations (:func:`flowstruct.api.public`,
``accessor=...``), one per function that takes a history: none is written here by hand.
"""

from __future__ import annotations

import inspect

import xarray as xr

from . import api


def _vgt_keywords(f, kwargs):
    """``kwargs`` split into the keywords of ``f`` and those of the VGT that a missing
    ``A`` is computed with (:func:`flowstruct.velocity_gradient`); a keyword both take
    (``backend``) goes to both."""
    own = inspect.signature(f).parameters
    vgt = inspect.signature(api.PUBLIC["velocity_gradient"].obj).parameters
    mine = {k: v for k, v in kwargs.items() if k in own}
    theirs = {k: v for k, v in kwargs.items() if k not in own or k in vgt}
    return mine, theirs


def _method(f, kind):
    """The accessor method that calls ``f`` on this Dataset as ``kind`` says
    (:data:`flowstruct.api.ACCESSOR_KINDS`)."""
    if kind == "dataset":
        def method(self, *args, **kwargs):
            return f(self._ds, *args, **kwargs)
        how = "of this Dataset"
    elif kind == "after":
        def method(self, first, *args, **kwargs):
            return f(first, self._ds, *args, **kwargs)
        how = "on this Dataset's particles"
    elif kind == "tensor":
        def method(self, A=None, *args, **kwargs):
            mine, theirs = _vgt_keywords(f, kwargs)
            return f(self._vgt(A, theirs), *args, **mine)
        how = ("of ``A`` (default: this Dataset's VGT, computed with the keywords it does "
               "not take passed to :func:`flowstruct.velocity_gradient`)")
    else:  # "invariants"
        def method(self, A=None, *args, **kwargs):
            return f(self.invariants(A, *args, **kwargs))
        how = "of the invariants of ``A`` (default: this Dataset's VGT)"
    method.__name__ = f.__name__
    method.__qualname__ = f"FlowstructAccessor.{f.__name__}"
    summary = (inspect.getdoc(f) or "").split("\n\n")[0]
    method.__doc__ = f":func:`flowstruct.{f.__name__}` {how}.\n\n{summary}"
    method.__signature__ = _signature(f, kind)
    return method


def _signature(f, kind):
    """The method's signature, for help() and editors: ``f``'s without the Dataset."""
    P = inspect.Parameter
    params = list(inspect.signature(f).parameters.values())
    if kind == "dataset":
        rest = params[1:]
    elif kind == "after":
        rest = params[:1] + params[2:]
    else:  # "tensor", "invariants": A optional, the VGT's keywords accepted
        rest = [P("A", P.POSITIONAL_OR_KEYWORD, default=None)]
        rest += [p for p in params[1:] if p.kind is not P.VAR_KEYWORD and kind == "tensor"]
        rest.append(P("kwargs", P.VAR_KEYWORD))
    return inspect.Signature([P("self", P.POSITIONAL_OR_KEYWORD)] + rest)


def _accessor_class():
    """The accessor class, one method per public function declared with ``accessor``."""
    def __init__(self, ds):
        self._ds = ds

    def _vgt(self, A, kwargs):
        return self.velocity_gradient(**kwargs) if A is None else A

    namespace = {"__init__": __init__, "_vgt": _vgt, "__module__": __name__,
                 "__doc__": "Flow-structure analysis of a particle-history Dataset "
                            "(``open_history`` layout)."}
    for name, (f, kind) in api.accessor_methods().items():
        namespace[name] = _method(f, kind)
    return type("FlowstructAccessor", (), namespace)


# The parts declare their public functions when imported (before the class is made).
from . import batch, eulerian, export, gradients, io, lagrangian, structures  # noqa: E402,F401

FlowstructAccessor = xr.register_dataset_accessor("flowstruct")(_accessor_class())
