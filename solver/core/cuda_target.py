"""The CUDA target: whether kernels can run here, and how a kernel is launched.

Shared by the solver's CUDA backend (:mod:`solver.backends.cuda`) and flowstruct's CUDA
analysis kernels (:mod:`flowstruct.gradients.cuda_kernels`). Importing this module does not import
``numba.cuda``; :func:`require_cuda` does, and fails with a message naming what is missing.
"""

from __future__ import annotations

import os

from numba.core import config

#: Threads per block: one warp under the simulator (it runs every thread as a Python
#: thread), 128 on a device.
BLOCK = 32 if config.ENABLE_CUDASIM else 128


def blocks(n: int) -> int:
    """Blocks of :data:`BLOCK` threads that cover ``n`` items (at least one)."""
    return max(1, (n + BLOCK - 1) // BLOCK)


def launch(kernel, n, *args):
    """Launch ``kernel`` with one thread per item of ``n``."""
    kernel[blocks(n), BLOCK](*args)


INSTALL_HINT = ('install the CUDA target with `pip install ".[cuda]"` (numba-cuda), and an '
                'NVIDIA driver; or run without a GPU under the CUDA simulator by setting '
                'NUMBA_ENABLE_CUDASIM=1 before Python starts (slow: tests only)')


def simulator_enabled() -> bool:
    """Whether numba runs CUDA kernels in its pure-Python simulator."""
    from numba.core import config

    return bool(config.ENABLE_CUDASIM)


def require_cuda():
    """``numba.cuda`` if kernels can run here (a GPU, or the simulator); else RuntimeError.

    The message names what is missing: the numba CUDA target, a GPU or its driver.
    """
    try:
        from numba import cuda
    except ImportError as exc:  # numba without its CUDA target (removed from numba core)
        raise RuntimeError(
            f"backend 'cuda' needs numba's CUDA target, which is not installed ({exc}); "
            f"{INSTALL_HINT}") from exc
    if simulator_enabled():
        return cuda
    try:
        available = cuda.is_available()
    except Exception as exc:  # a broken driver or toolkit raises instead of answering
        raise RuntimeError(
            f"backend 'cuda': numba.cuda could not query the GPU ({type(exc).__name__}: "
            f"{exc}); check the NVIDIA driver and CUDA toolkit, or {INSTALL_HINT}") from exc
    if not available:
        visible = os.environ.get("CUDA_VISIBLE_DEVICES")
        extra = f" (CUDA_VISIBLE_DEVICES={visible!r})" if visible is not None else ""
        raise RuntimeError(
            "backend 'cuda' needs an NVIDIA GPU with a working driver, and numba.cuda finds "
            f"none{extra}: no CUDA-capable device, no driver (libcuda), or the CUDA "
            f"toolkit libraries (NVVM) are missing; use backend 'cpu' here, or "
            f"{INSTALL_HINT}")
    return cuda
