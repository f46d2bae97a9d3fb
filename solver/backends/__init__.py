"""The backends of the stepper: each holds the particle arrays and does the array work that
:class:`solver.integrator.Stepper` asks of it through :class:`solver.backends.ops.StepperOps`
(:mod:`solver.backends.cpu_ops` on the host, :mod:`solver.backends.cuda` on a GPU)."""

from __future__ import annotations


def make_ops(backend, setup, rows):
    """The :class:`~solver.backends.ops.StepperOps` of ``backend`` (``"cpu"`` or
    ``"cuda"``; ``"cpu-gather"``: the CPU with the device's gathers, for parity checks,
    :mod:`solver.backends.cpu_gather`) for a run described by ``setup``
    (:class:`~solver.backends.ops.OpsSetup`), holding the particles ``rows``
    (:class:`~solver.backends.ops.NewRows`).

    Raises ValueError for another name, RuntimeError for ``"cuda"`` without a usable GPU
    (at once; nothing falls back)."""
    if backend == "cpu":
        from .cpu_ops import CpuOps

        return CpuOps(setup, rows)
    if backend == "cuda":
        from .cuda import CudaOps

        return CudaOps(setup, rows)
    if backend == "cpu-gather":  # the CPU's parity mode (solver.backends.cpu_gather)
        from .cpu_gather import CpuGatherOps

        return CpuGatherOps(setup, rows)
    raise ValueError(f"unknown backend {backend!r}; available: cpu, cuda, cpu-gather")
