"""Compile every CUDA kernel of the GPU backend to PTX, without a GPU.

The CUDA simulator runs the kernels as Python, so it cannot catch what only the real
compiler rejects (typing of device functions, unsupported operations). This check drives
a stepper of backend ``cuda`` (:class:`solver.backends.cuda.CudaOps`) through start-up and
a few steps on the parity scenes with every launch replaced by ``numba.cuda.compile_ptx``
of that kernel for the argument types the launch would have had (so the signatures are
exactly the real ones, float32 and float64, 2D and 3D). Kernels are compiled, not run:
the state stays as set up.

Needs numba's CUDA target and NVVM, but no driver or device::

    pip install "numba-cuda[cu12]" nvidia-cuda-nvcc-cu12
    PYTHONPATH=tests python -m cuda_tools.cuda_ptx_check   # prints each kernel and signature

Exits 1 if any kernel fails to compile.
"""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

import numpy as np


class _HostArray(np.ndarray):
    """A NumPy array with the DeviceNDArray methods the stepper calls."""

    def copy_to_host(self):
        return np.array(self)

    def copy_to_device(self, other):
        self[...] = np.asarray(other)


def main(argv=None) -> int:
    import numba
    from numba import cuda

    from cuda_tools import cuda_parity
    from solver.backends import cuda as backend

    cuda.device_array = lambda shape, dtype=np.float64: np.zeros(shape, dtype).view(_HostArray)
    cuda.to_device = lambda a: np.array(a).view(_HostArray)
    cuda.synchronize = lambda: None
    backend.require_cuda = lambda: cuda
    backend.simulator_enabled = lambda: True  # no device to name or to ask for memory

    from solver.backends import cuda_kernels

    cc = (9, 0)
    # Device functions compile for the current device's compute capability: name one.
    from numba.cuda import dispatcher

    dispatcher.get_current_device = lambda: SimpleNamespace(compute_capability=cc)
    done: set = set()
    failures = []

    def compile_launch(kernel, n, *args):
        sig = tuple(numba.typeof(np.asarray(a)) if isinstance(a, np.ndarray)
                    else numba.typeof(a) for a in args)
        key = (kernel.py_func.__name__, sig)
        if key in done:
            return
        done.add(key)
        t0 = time.perf_counter()
        try:
            cuda.compile_ptx(kernel.py_func, sig, cc=cc)
            status = "ok"
        except Exception as exc:  # noqa: BLE001 (report every failure, then exit 1)
            failures.append((key, exc))
            status = f"FAILED: {type(exc).__name__}: {str(exc).splitlines()[0]}"
        print(f"  {key[0]:24s} {time.perf_counter() - t0:5.1f} s  {status}  "
              f"({', '.join(map(str, sig))})", flush=True)

    cuda_kernels.launch = compile_launch
    names = (sys.argv[1:] if argv is None else argv) or list(cuda_parity.CASES)
    for name in names:
        print(f"{name}:", flush=True)
        result = cuda_parity.run_case(name, "cuda", steps=2)
        assert result["position"].shape[0] > 0
    # Kernels the parity cases do not launch: pair counting, row gathers, long scans.
    from solver.geometry import build_particles
    from solver.runner import make_stepper

    scene, _ = cuda_parity.load_case("still_water_3d")
    s = make_stepper(scene, build_particles(scene), "cuda")
    s.initialise()
    s.pair_count()
    s.rows_of_kind(0)  # gather_rows_2d (the inlet watches its rows this way)
    cuda_kernels.Scan(1000)(cuda.to_device(np.zeros(1000, np.int32)))  # multi-level scan

    # flowstruct's analysis kernels (backend="cuda"), through their host wrappers.
    from flowstruct.gradients import cuda_kernels as cuda_analysis

    cuda.device_array_like = lambda a: np.zeros_like(a).view(_HostArray)
    cuda_analysis.launch = compile_launch
    from flowstruct.gradients.vgt_loops import Frame
    from solver.core.kernels import PairKernel
    from solver.core.neighbours import PairBox, PairList

    kernel = PairKernel(0, 0.1, 10.0, 0.04, 1.0, 1.0, 10.0)
    box = PairBox(np.zeros(3, bool), np.ones(3))
    for dim in (2, 3):
        n = 10
        frame = Frame(np.zeros((n, dim)), np.ones(n), np.zeros(n, np.int8))
        neighbours = PairList(np.zeros((n, 4), np.int32), np.zeros(n, np.int32))
        cuda_analysis.vgt_sums(frame, np.zeros((n, dim)), neighbours, kernel, box, True)
        cuda_analysis.smooth(np.zeros((n, dim, dim)), frame, neighbours, kernel, box, 0.5, 1)
        cuda_analysis.tensor_invariant_inputs(np.zeros((n, dim, dim)))
    print(f"{len(done)} kernel signatures compiled to PTX for sm_{cc[0]}{cc[1]}, "
          f"{len(failures)} failed")
    for key, exc in failures:
        print(f"FAILED {key[0]}: {exc}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
