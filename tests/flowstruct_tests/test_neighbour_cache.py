"""flowstruct.gradients.neighbour_cache.NeighbourCache: memoisation, eviction, safe recycling of
list memory, and many threads at once (dask's threaded scheduler)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import flowstruct
from flowstruct.gradients import search
from flowstruct.gradients.neighbour_cache import NeighbourCache


def builder(calls, n=4):
    """A ``build(spare)`` that counts its calls and fills ``spare`` when it fits."""

    def build(spare):
        calls.append(spare)
        buffer = spare if spare is not None and spare.shape == (n,) else np.empty(n)
        buffer[:] = len(calls)
        return (buffer, len(calls)), buffer

    return build


def test_memoises_and_evicts_least_recently_used():
    cache, calls = NeighbourCache(size=2), []
    first = cache.get_or_build("a", builder(calls))
    assert cache.get_or_build("a", builder(calls)) is first and len(calls) == 1
    cache.get_or_build("b", builder(calls))
    cache.get_or_build("a", builder(calls))  # a is now the most recent
    cache.get_or_build("c", builder(calls))  # evicts b
    assert "a" in cache and "c" in cache and "b" not in cache and len(cache) == 2
    assert cache.newest()[1] == 3
    cache.clear()
    assert len(cache) == 0 and cache.newest() is None and cache.spare() is None
    with pytest.raises(ValueError, match="size"):
        NeighbourCache(size=0)


def test_recycles_only_buffers_nobody_holds():
    cache, calls = NeighbourCache(size=1), []
    held = cache.get_or_build("a", builder(calls))[0]
    cache.get_or_build("b", builder(calls))  # evicts a, whose buffer we hold
    assert cache.spare() is None
    np.testing.assert_array_equal(held, 1.0)
    cache.get_or_build("c", builder(calls))  # evicts b, nobody holds it
    spare = cache.spare()
    assert spare is not None
    del spare
    cache.get_or_build("d", builder(calls))  # is given b's buffer to fill
    assert calls[-1] is not None
    assert not NeighbourCache(recycle=False).recycle


def test_many_threads_hammering_the_cache():
    # 8 threads, 4 keys, a cache of 2: constant hits, misses and evictions racing. Every
    # value a thread gets must be its key's, and stay so while the thread holds it
    # (a recycled buffer handed on under a holder would be overwritten).
    cache = NeighbourCache(size=2)
    errors = []
    n = 64

    def build_for(key):
        def build(spare):
            buffer = spare if spare is not None else np.empty(n, dtype=np.int64)
            buffer[:] = key
            return (key, buffer), buffer
        return build

    def work(seed):
        rng = np.random.default_rng(seed)
        try:
            for _ in range(2000):
                key = int(rng.integers(4))
                got_key, buffer = cache.get_or_build(key, build_for(key))
                if got_key != key or not np.all(buffer == key):
                    errors.append((key, got_key))
                for _ in range(3):  # hold it a little while others evict
                    if not np.all(buffer == key):
                        errors.append(("overwritten", key))
                del buffer
        except Exception as err:  # noqa: BLE001  (reported below, with the thread's seed)
            errors.append((seed, repr(err)))

    threads = [threading.Thread(target=work, args=(s,)) for s in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[:5]
    assert len(cache) == 2


def test_threads_computing_vgts_agree_with_one_thread():
    # The real cache under threads: frames analysed concurrently (as dask's threaded
    # scheduler does) give exactly the serial results.
    rng = np.random.default_rng(2)
    dx = 0.1
    g = np.arange(8) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = x + rng.uniform(-0.2, 0.2, x.shape) * dx
    v = rng.normal(size=x.shape)
    frames = [flowstruct.from_arrays(x + k * 1e-9, v, 1000.0 * dx**3, np.full(len(x), 1e3),
                                     1.2 * dx) for k in range(4)]
    search.NEIGHBOUR_CACHE.clear()
    expected = [flowstruct.smooth_vgt(flowstruct.velocity_gradient(ds), ds, 0.5).values
                for ds in frames]
    results, errors = {}, []

    def work(t):
        try:
            for r in range(6):
                k = (t + r) % 4
                ds = frames[k]
                results.setdefault(k, []).append(
                    flowstruct.smooth_vgt(flowstruct.velocity_gradient(ds), ds, 0.5).values)
        except Exception as err:  # noqa: BLE001
            errors.append(repr(err))

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for k, got in results.items():
        for values in got:
            np.testing.assert_array_equal(values, expected[k])
