"""Fig. 7's mechanism on a known answer: eq. 28 smoothing lowers the variance of R that
noise adds to a VGT estimate.

The paper reports that smoothing (eps_A) lowers the variance of the normalised R. On a
Burgers vortex sampled on jittered particles, with random noise added to the velocities, the
variance of R over the core is far above that of the exact gradient; eq. 28 must bring it
down monotonically in eps_A toward the exact value (and never below it by more than the
estimate's own bias). On the coarse Test Case I runs the measured variance rises slightly with
eps_A instead (reported in the issue): there the spread is physical, not noise.
"""

import warnings

import numpy as np
import pytest
from test_vgt_accuracy import burgers

import flowstruct

DX = 0.1


@pytest.fixture(scope="module")
def noisy_vortex():
    rng = np.random.default_rng(1)
    axis = (np.arange(30) + 0.5) * DX - 1.5
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    x = x + 0.2 * DX * rng.uniform(-1, 1, x.shape)
    v, exact = burgers(x, gamma=2.0, a=1.0, nu=0.25)
    v = v + 0.05 * np.std(v) * rng.standard_normal(v.shape)   # 5% noise
    ds = flowstruct.from_arrays(x, v, 1000.0 * DX**3, np.full(len(x), 1000.0), 1.18 * DX)
    core = np.linalg.norm(x, axis=1) < 1.0   # away from the cloud's edge
    return ds.isel(time=0), exact, core


def _r_variance(A, core):
    An = A / np.linalg.norm(A, axis=(1, 2))[:, None, None]
    return float(np.var(-np.linalg.det(An)[core]))


def test_smoothing_lowers_the_variance_of_r_toward_the_exact_one(noisy_vortex):
    frame, exact, core = noisy_vortex
    A = flowstruct.velocity_gradient(frame)
    exact_var = _r_variance(exact, core)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        variances = [_r_variance((flowstruct.smooth_vgt(A, frame, eps) if eps else A).values,
                                 core) for eps in (0.0, 0.25, 0.5, 1.0)]
    # Noise makes var(R) about 10x the exact one (measured 5.1e-4 against 4.6e-5).
    assert variances[0] > 5 * exact_var
    # Each step of eps_A lowers it (measured 5.1e-4, 3.9e-4, 2.9e-4, 1.5e-4) ...
    assert np.all(np.diff(variances) < 0), variances
    # ... toward the exact value, not below it.
    assert variances[-1] > exact_var
