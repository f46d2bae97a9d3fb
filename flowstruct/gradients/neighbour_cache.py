"""A small, thread-safe, least-recently-used memo of neighbour lists, with list recycling,
and the :class:`Workspace` of the pair loops' working arrays.

:func:`flowstruct.velocity_gradient` and then :func:`flowstruct.smooth_vgt` on the same
frame (the paper's chain, ``docs/method.md §2``) search the frame's neighbours once: the
search is memoised by a :class:`NeighbourCache`. Under dask's threaded scheduler several
frames are analysed at once, so every look-up, insertion and eviction happens under one
lock; the search itself runs outside it (two threads may search different frames at the
same time; two threads missing on the same frame both search it, and the first result
stays).

Recycling. First touching the fresh memory of a large list costs page faults (0.05-0.6 s
for the 0.4 GB of a 1M-particle 3D list, a fifth of the chain or more), so the list array
of an evicted entry is handed to the next search to fill, *when nobody else can reach it*.
That is decided by its reference count, under the lock, after the cache dropped its own
references: every Python object through which the array's memory can be read or written
(the caller's result tuple, a local variable, a numpy view, a memoryview) holds a strong
reference to the array itself (a numpy view's ``base`` is the first array that owns its
data or whose base is not an array: the list array, numpy- or numba-allocated). So a count
of only this function's own references means no such object exists, and none can be made
later: the entry is no longer in the cache, and there is no other way to reach it. The
proof needs exact reference counts, i.e. CPython with the GIL; elsewhere nothing is
recycled.
"""

from __future__ import annotations

import collections
import sys
import sysconfig
import threading

import numpy as np

#: Exact reference counts (see the module docstring): recycling is safe only there.
_EXACT_REFCOUNTS = (sys.implementation.name == "cpython"
                    and not sysconfig.get_config_var("Py_GIL_DISABLED"))


class NeighbourCache:
    """The last ``size`` neighbour lists, keyed by the caller (e.g. a digest of the frame).

    ``get_or_build(key, build)`` returns the memoised value of ``key``, or calls
    ``build(spare)`` and memoises what it returns. ``build`` returns ``(value, buffer)``:
    ``buffer`` is the array inside ``value`` that may be recycled once the entry is evicted
    and nobody holds it (or None); ``spare`` is such an array from an earlier eviction, or
    None, for ``build`` to fill if its shape fits (it is nobody else's). Values are shared
    between callers and must not be modified.
    """

    def __init__(self, size: int = 2, recycle: bool = True):
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size!r}")
        self.size = int(size)
        self.recycle = bool(recycle) and _EXACT_REFCOUNTS
        self._lock = threading.Lock()
        self._entries: collections.OrderedDict = collections.OrderedDict()
        self._spare = None

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def __contains__(self, key) -> bool:
        with self._lock:
            return key in self._entries

    def get_or_build(self, key, build):
        """The value memoised under ``key``, built by ``build(spare)`` on a miss."""
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
                return entry[0]
            spare, self._spare = self._spare, None
        value, buffer = build(spare)
        del spare  # filled by build, or not used: either way not ours to hand on
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:  # another thread built it meanwhile: share one copy
                self._entries.move_to_end(key)
                return entry[0]
            self._entries[key] = (value, buffer)
            while len(self._entries) > self.size:
                self._evict()
        return value

    def newest(self):
        """The most recently used value, or None when empty."""
        with self._lock:
            if not self._entries:
                return None
            return next(reversed(self._entries.values()))[0]

    def clear(self):
        """Forget every entry and the spare list (frees their memory once callers let go)."""
        with self._lock:
            self._entries.clear()
            self._spare = None

    def spare(self):
        """The array the next search may fill, or None (for tests: do not write into it)."""
        with self._lock:
            return self._spare

    def _evict(self):
        """Drop the least recently used entry; keep its buffer as the spare if nobody else
        holds it (called under the lock)."""
        _, entry = self._entries.popitem(last=False)
        buffer = entry[1]
        del entry  # the value (and any reference it makes to the buffer) is now others'
        # References: ``buffer`` here and getrefcount's argument. Anything more is a caller.
        if self.recycle and buffer is not None and sys.getrefcount(buffer) == 2:
            self._spare = buffer


class Workspace:
    """Working arrays lent to one frame's pair loops and taken back after it, so that the
    next frame of the same size reuses their memory instead of touching fresh pages.

    ``take(shape, dtype)`` lends an array of that shape and type (contents undefined):
    one given back earlier, or a new one. ``give(*arrays)`` takes arrays back once the
    caller holds no reference to them (they must never be a result handed to a user: the
    next frame overwrites them). Thread-safe: frames analysed at once by dask's threads
    each take their own arrays. At most ``keep`` arrays of one shape and type are kept.
    """

    def __init__(self, keep: int = 3):
        self.keep = int(keep)
        self._lock = threading.Lock()
        self._free: dict = {}

    def take(self, shape, dtype):
        """An array of ``shape`` and ``dtype``, uninitialised."""
        key = (tuple(int(n) for n in shape), np.dtype(dtype).str)
        with self._lock:
            free = self._free.get(key)
            if free:
                return free.pop()
        return np.empty(key[0], dtype=dtype)

    def give(self, *arrays):
        """Take ``arrays`` back for later frames."""
        with self._lock:
            for array in arrays:
                free = self._free.setdefault((array.shape, array.dtype.str), [])
                if len(free) < self.keep and all(array is not x for x in free):
                    free.append(array)

    def clear(self):
        """Drop every array kept (frees their memory)."""
        with self._lock:
            self._free.clear()
