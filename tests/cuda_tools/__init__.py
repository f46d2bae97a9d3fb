"""CUDA test tools, kept out of the installed package: CPU-GPU parity cases
(:mod:`cuda_tools.cuda_parity`) and the PTX compile check (:mod:`cuda_tools.cuda_ptx_check`).

They import ``solver`` and, for the PTX check, ``flowstruct``, which the solver itself
must never do (tests/test_architecture.py). Import them with ``tests/`` on ``sys.path``
(pytest puts it there; benchmarks/gpu_check.py adds it)::

    PYTHONPATH=tests python -m cuda_tools.cuda_ptx_check
"""
