"""numba's on-disk cache, keyed by the whole source of a package rather than one file's.

numba stamps a cached function with the contents of the file that defines it, and nothing
else. The pair loops inline functions of other files (``cpu.py``'s shells inline the
generated sweeps, which inline ``pair_terms.py``, ``physics.py`` and ``kernels.py``), so after
an edit to one of those, or a ``git pull`` into the README's editable install, a loop whose
own file did not change would run its old machine code: the old physics, silently. An index
that pickled a record since renamed (``NeighbourList``) would also fail to load, with an
``AttributeError`` in the middle of a run.

Here every compiled function of ``solver`` (with the sweeps it generates, modules named
``solver_*``) and of ``flowstruct`` is cached one folder deeper than numba would put it, in
``src-<stamp>``, where the stamp hashes every source file of its package (``solver``; for
``flowstruct``, ``flowstruct`` and ``solver/core``, which it inlines). A change anywhere in the
package compiles afresh; an old folder is never read. numba's own choice of place is kept
(``NUMBA_CACHE_DIR``, else the ``__pycache__`` beside the file, else the user's cache folder).
Old ``src-*`` folders stay until removed (a few MB per version of the code).

:func:`install` registers the locators; importing :mod:`solver.core` calls it, before any
module of either package compiles a function.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from numba.core import caching

#: The folder holding the ``solver`` and ``flowstruct`` packages (the checkout, or site-packages).
PACKAGES_ROOT = Path(__file__).resolve().parents[2]

#: The source folders whose files stamp each package's compiled functions.
STAMPED_SOURCES = {"solver": ("solver",), "flowstruct": ("flowstruct", "solver/core")}


def source_stamp(root: Path, folders) -> str:
    """A hash of every ``*.py`` file under ``folders`` of ``root``: their paths relative to
    ``root`` and their contents (not their times, which a checkout changes freely)."""
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted((Path(root) / folder).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


@functools.cache
def package_stamp(package: str) -> str:
    """:func:`source_stamp` of ``package``'s :data:`STAMPED_SOURCES`, once per process."""
    return source_stamp(PACKAGES_ROOT, STAMPED_SOURCES[package])


def package_of(module_name: str) -> str | None:
    """``"solver"`` or ``"flowstruct"`` for a function of that package (or of a sweep module
    ``solver_*`` the solver generated), else None: numba's own locators take it."""
    for package in STAMPED_SOURCES:
        if module_name == package or module_name.startswith((package + ".", package + "_")):
            return package
    return None


class _SourceStamped:
    """A numba cache locator whose folder is its base's, one level down: ``src-<stamp>``."""

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._stamped_path = os.path.join(
            super().get_cache_path(), "src-" + package_stamp(package_of(py_func.__module__)))

    def get_cache_path(self):
        return self._stamped_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if package_of(getattr(py_func, "__module__", None) or "") is None:
            return None
        return super().from_function(py_func, py_file)


def _stamped(base):
    return type(f"SourceStamped{base.__name__}", (_SourceStamped, base), {})


#: numba's three file-backed locators, in numba's order of preference, source-stamped.
LOCATORS = tuple(_stamped(base) for base in (caching.UserProvidedCacheLocator,
                                             caching.InTreeCacheLocator,
                                             caching.UserWideCacheLocator))


def install() -> None:
    """Put :data:`LOCATORS` before numba's own (once; numba asks each in turn)."""
    classes = caching.CacheImpl._locator_classes
    if not any(issubclass(c, _SourceStamped) for c in classes):
        classes[:0] = LOCATORS
