"""flowstruct.gradients.cuda_kernels: the grid shells of the VGT sums, the smoothing and the
invariants' contractions, under numba's CUDA simulator (no GPU needed), against the CPU
loops on one tiny frame: the same bodies in the same order, so equal to the bit; and the
corrected VGT of a solid rotation exact. The simulator must be on before numba is imported,
so the device side runs in a subprocess."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]

SCRIPT = """
import math, sys
import numpy as np
sys.path.insert(0, {here!r})
from _gradient_frames import FIELDS, arrays, geometry, lattice
from flowstruct.gradients import cuda_kernels, gradient, search, smoothing
from flowstruct.gradients.vgt_loops import vgt_contractions

x = lattice(2, 7, jitter=0.25)
G = np.asarray(FIELDS[2]["rotation"])
position, velocity, density, mass, kind = arrays(x, G)
kind[:6] = 1  # walls
volume = search._volume(mass, density)
found, _ = search._neighbours(position, kind, volume, geometry(2))
frame, neighbours, kernel, box = found.records(search._to_cells(volume, found.order))
v = search._to_cells(velocity, found.order)
settings = gradient.GradientSettings(True, True, math.inf, 0.0)
n = len(x)
cpu, cpu_valid = np.empty((n, 2, 2)), np.empty(n, bool)
gradient._gradient_sums(frame, v, neighbours, kernel, box, settings, cpu, cpu_valid)
sph, moment = cuda_kernels.vgt_sums(frame, v, neighbours, kernel, box, True)
gpu, gpu_valid = gradient._correct(sph, moment, frame.kind, settings)
work = (np.empty((n, 2, 2)), np.empty(n), np.empty(n), np.empty(n, bool))
s_cpu, d_cpu = smoothing._smooth(cpu.copy(), frame, neighbours, kernel, box, 0.5, 2, work)
s_gpu, d_gpu = cuda_kernels.smooth(cpu, frame, neighbours, kernel, box, 0.5, 2)
inv_gpu = cuda_kernels.tensor_invariant_inputs(s_cpu)
inv_cpu = np.array([vgt_contractions(s_cpu, a, 0.0) for a in range(n)]).T
np.savez(sys.argv[1], cpu=cpu, gpu=gpu, cpu_valid=cpu_valid, gpu_valid=gpu_valid,
         s_cpu=s_cpu, s_gpu=s_gpu, d_cpu=d_cpu, d_gpu=d_gpu, inv_cpu=inv_cpu,
         inv_gpu=np.array(inv_gpu), G=G)
"""


@pytest.mark.slow
def test_simulated_kernels_equal_the_cpu_loops(tmp_path):
    npz = tmp_path / "out.npz"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(here=str(Path(__file__).parent)))
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    proc = subprocess.run([sys.executable, str(script), str(npz)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = np.load(npz)
    for key in ("", "s_", "d_", "inv_"):
        a, b = (r[f"{key}cpu"], r[f"{key}gpu"]) if key != "" else (r["cpu"], r["gpu"])
        np.testing.assert_array_equal(b, a, err_msg=key or "vgt")
    np.testing.assert_array_equal(r["gpu_valid"], r["cpu_valid"])
    valid = r["gpu_valid"]
    assert valid.sum() > 20
    # Walls carry v = G x: every valid particle's corrected VGT is the rotation, exactly.
    np.testing.assert_allclose(r["gpu"][valid], np.broadcast_to(r["G"], r["gpu"][valid].shape),
                               rtol=0, atol=1e-10)
