"""Tiny particle frames with known velocity gradients, shared by the tests of
flowstruct.gradients' modules (solid rotation and pure strain: the corrected VGT is exact)."""

import numpy as np

import flowstruct
from solver.core.kernels import smoothing_length

DX = 0.1
RHO0 = 1000.0
NEIGHBOURS = {2: 24.0, 3: 55.0}

#: Solid rotation about z (and, in 3D, a tilted axis) and pure (traceless) strain.
FIELDS = {
    2: {"rotation": [[0.0, -1.3], [1.3, 0.0]], "strain": [[0.7, 0.0], [0.0, -0.7]]},
    3: {"rotation": [[0.0, -1.3, 0.5], [1.3, 0.0, -0.2], [-0.5, 0.2, 0.0]],
        "strain": [[0.7, 0.0, 0.0], [0.0, -0.3, 0.0], [0.0, 0.0, -0.4]]},
}


def lattice(dim, side, jitter=0.0, seed=0, shuffle=True):
    """A square/cubic lattice of ``side`` points per axis, jittered by ``jitter`` dx and
    stored in random order (as a solver history is)."""
    axis = np.arange(side) * DX
    x = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    rng = np.random.default_rng(seed)
    x = x + jitter * DX * rng.uniform(-1.0, 1.0, x.shape)
    return x[rng.permutation(len(x))] if shuffle else x


def h_of(dim):
    return smoothing_length(DX, NEIGHBOURS[dim], dim)


def geometry(dim, periodic=None, lower=None, upper=None):
    """What flowstruct.gradients.search._geometry returns for such a frame."""
    return {"kernel": "wendland_c2", "h": h_of(dim), "dimension": dim,
            "periodic": np.zeros(dim, bool) if periodic is None else np.asarray(periodic),
            "lower": lower, "upper": upper}


def arrays(x, G, kind=None):
    """``(position, velocity, density, mass, kind)`` of a frame with ``v = G x + drift``."""
    n, dim = x.shape
    v = x @ np.asarray(G, float).T + 0.25
    return (x, v, np.full(n, RHO0), np.full(n, RHO0 * DX**dim),
            np.zeros(n, np.int8) if kind is None else np.asarray(kind, np.int8))


def dataset(x, v, kind=None, **attrs):
    dim = x.shape[-1]
    return flowstruct.from_arrays(x, v, RHO0 * DX**dim, np.full(len(x), RHO0), h_of(dim),
                                  kind=kind, **attrs).isel(time=0)


def interior(x, h):
    """Particles more than one kernel support (2 h) from the block's faces."""
    return np.all((x > x.min(axis=0) + 2 * h) & (x < x.max(axis=0) - 2 * h), axis=1)
