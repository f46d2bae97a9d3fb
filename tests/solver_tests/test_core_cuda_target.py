"""solver.core.cuda_target: the launch geometry (blocks of BLOCK threads covering n items) and
require_cuda's answers: numba.cuda where kernels can run, else one message naming what is
missing. The GPU's absence or presence is faked, so these run on any machine."""

from __future__ import annotations

import builtins

import pytest
from numba.core import config

from solver.core import cuda_target


def test_block_is_a_warp_under_the_simulator_else_128():
    assert cuda_target.BLOCK == (32 if config.ENABLE_CUDASIM else 128)


@pytest.mark.parametrize("n, blocks", [(0, 1), (1, 1), ("B", 1), ("B+1", 2), ("10B", 10),
                                       ("10B+1", 11)])
def test_blocks_cover_the_items(n, blocks):
    b = cuda_target.BLOCK
    n = {"B": b, "B+1": b + 1, "10B": 10 * b, "10B+1": 10 * b + 1}.get(n, n)
    assert cuda_target.blocks(n) == blocks
    assert cuda_target.blocks(n) * b >= n


def test_launch_configures_one_thread_per_item():
    calls = []

    class Kernel:
        def __getitem__(self, geometry):
            return lambda *args: calls.append((geometry, args))

    cuda_target.launch(Kernel(), 5 * cuda_target.BLOCK - 1, "a", 2)
    assert calls == [((5, cuda_target.BLOCK), ("a", 2))]


def test_simulator_enabled_reads_numba_config(monkeypatch):
    monkeypatch.setattr(config, "ENABLE_CUDASIM", 1)
    assert cuda_target.simulator_enabled() is True
    monkeypatch.setattr(config, "ENABLE_CUDASIM", 0)
    assert cuda_target.simulator_enabled() is False


@pytest.fixture
def cuda(monkeypatch):
    cuda = pytest.importorskip("numba.cuda")
    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: False)
    return cuda


def test_require_cuda_under_the_simulator_needs_no_gpu(monkeypatch):
    cuda = pytest.importorskip("numba.cuda")
    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: True)
    monkeypatch.setattr(cuda, "is_available", lambda: pytest.fail("asked for a GPU"))
    assert cuda_target.require_cuda() is cuda


def test_require_cuda_with_a_gpu(cuda, monkeypatch):
    monkeypatch.setattr(cuda, "is_available", lambda: True)
    assert cuda_target.require_cuda() is cuda


def test_require_cuda_without_a_gpu_names_what_is_missing(cuda, monkeypatch):
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    with pytest.raises(RuntimeError) as err:
        cuda_target.require_cuda()
    message = str(err.value)
    assert message.startswith("backend 'cuda' needs an NVIDIA GPU with a working driver, and "
                              "numba.cuda finds none: no CUDA-capable device")
    assert "use backend 'cpu' here" in message and cuda_target.INSTALL_HINT in message
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    with pytest.raises(RuntimeError, match=r"finds none \(CUDA_VISIBLE_DEVICES=''\)"):
        cuda_target.require_cuda()


def test_require_cuda_with_a_broken_driver(cuda, monkeypatch):
    def broken():
        raise OSError("libcuda.so: cannot open shared object file")

    monkeypatch.setattr(cuda, "is_available", broken)
    with pytest.raises(RuntimeError, match=r"^backend 'cuda': numba.cuda could not query the "
                                           r"GPU \(OSError: libcuda.so: cannot open"):
        cuda_target.require_cuda()


def test_require_cuda_without_the_cuda_target(monkeypatch):
    real = builtins.__import__

    def no_cuda(name, globals=None, locals=None, fromlist=(), level=0):
        if name == "numba" and fromlist and "cuda" in fromlist:
            raise ImportError("No module named 'numba.cuda'")
        return real(name, globals, locals, fromlist, level)

    monkeypatch.setattr(builtins, "__import__", no_cuda)
    with pytest.raises(RuntimeError) as err:
        cuda_target.require_cuda()
    assert str(err.value).startswith("backend 'cuda' needs numba's CUDA target, which is not "
                                     "installed (No module named 'numba.cuda'); install the "
                                     'CUDA target with `pip install ".[cuda]"`')
    assert isinstance(err.value.__cause__, ImportError)


def test_importing_the_module_does_not_import_numba_cuda():
    import subprocess
    import sys

    code = ("import sys, solver.core.cuda_target; "
            "print('numba.cuda' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"
