"""Reading ``.npz`` members without unpickling arbitrary objects.

PySPH's ``.npz`` output (``pysph.solver.utils.dump``) stores everything, the particle
arrays included, as three 0-d object arrays (``particles``, ``solver_data``) beside a
plain ``version`` integer. numpy writes an object array as a pickle, and unpickling runs
whatever callable the pickle names, so ``np.load(..., allow_pickle=True)`` on a file from
elsewhere can run arbitrary code; with ``allow_pickle=False`` numpy refuses those members
altogether, i.e. every particle array.

:func:`load_member` reads a member the safe way: plain arrays with
``np.load(allow_pickle=False)``, object arrays with :class:`_RestrictedUnpickler`, which
builds only what pickle builds without calling anything (dicts, lists, tuples, strings,
numbers, bytes) plus numpy arrays, dtypes and scalars (the allow-list
:data:`_ALLOWED_GLOBALS`; the pattern of the Python documentation's "Restricting
Globals"). That is all a PySPH file holds. A pickle that names anything else is refused
with :class:`PickleRefused`, before anything it names is imported or called.
"""

from __future__ import annotations

import pickle
import zipfile

import numpy as np

#: (module, name) that a pickle in a PySPH file may name: numpy's array reconstruction
#: (``ndarray.__reduce__``), dtypes and scalars, under numpy 2's (``numpy._core``) and
#: numpy 1's (``numpy.core``) module names. None of them runs code from the file: the
#: elements of an object array go through this unpickler too.
_ALLOWED_GLOBALS = frozenset({
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
})


class PickleRefused(ValueError):
    """An object array whose pickle names a global outside :data:`_ALLOWED_GLOBALS`."""


class _RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`_ALLOWED_GLOBALS` (and no persistent ids)."""

    def find_class(self, module, name):
        if (module, name) in _ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise PickleRefused(f"it pickles {module}.{name}, which only full unpickling can "
                            "build")

    def persistent_load(self, pid):
        raise PickleRefused("it pickles a persistent id, which only full unpickling can "
                            "resolve")


def load_member(path, name, *, allow_pickle=False):
    """Member ``name`` (without ``.npy``) of the ``.npz`` file ``path``, as an ndarray.

    With ``allow_pickle=True``, numpy's own ``np.load(allow_pickle=True)``: trusted files
    only. Otherwise plain arrays through ``np.load(allow_pickle=False)`` and object arrays
    through the restricted unpickler (module docstring).

    Raises
    ------
    KeyError
        No such member.
    PickleRefused
        An object array that needs full unpickling.
    OSError, ValueError, zipfile.BadZipFile
        A file that is not a readable ``.npz``.
    """
    if allow_pickle:
        with np.load(path, allow_pickle=True) as data:
            return data[name]
    with np.load(path, allow_pickle=False) as data:
        if name not in data.files:
            raise KeyError(name)
        try:
            return data[name]
        except ValueError as error:
            if "allow_pickle" not in str(error):
                raise
    return _load_object_member(path, f"{name}.npy")


def _load_object_member(path, member):
    """An object-array ``.npy`` member, unpickled with :class:`_RestrictedUnpickler`."""
    with zipfile.ZipFile(path) as archive, archive.open(member) as f:
        version = np.lib.format.read_magic(f)
        read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                       (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read_header is None:
            raise ValueError(f"member {member}: .npy format version {version} not read "
                             "(1.0 and 2.0 are)")
        shape, _, dtype = read_header(f)
        if not dtype.hasobject:
            raise ValueError(f"member {member}: expected an object array, got {dtype}")
        array = _RestrictedUnpickler(f, encoding="ASCII").load()
    if not isinstance(array, np.ndarray) or array.shape != shape:
        raise ValueError(f"member {member}: the pickle does not hold the {shape} array its "
                         "header announces")
    return array
