"""The backends of the stepper: each holds the particle arrays and does the array work that
:class:`solver.integrator.Stepper` asks of it through :class:`solver.backends.ops.StepperOps`
(:mod:`solver.backends.cpu_ops` on the host, :mod:`solver.backends.cuda` on a GPU)."""

from __future__ import annotations


def make_ops(backend, setup, rows):
    """The :class:`~solver.backends.ops.StepperOps` of ``backend`` (``"cpu"`` or
    ``"cuda"``) for a run described by ``setup`` (:class:`~solver.backends.ops.OpsSetup`),
    holding the particles ``rows`` (:class:`~solver.backends.ops.NewRows`).

    Raises ValueError for another name, RuntimeError for ``"cuda"`` without a usable GPU
    (at once; nothing falls back)."""
    if backend == "cpu":
        from .cpu_ops import CpuOps

        return CpuOps(setup, rows)
    if backend == "cuda":
        from .cuda import CudaOps

        return CudaOps(setup, rows)
    raise ValueError(f"unknown backend {backend!r}; available: cpu, cuda")
