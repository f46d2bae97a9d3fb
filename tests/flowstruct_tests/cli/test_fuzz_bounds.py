"""Every count a user gives has an upper bound (solver.core.limits, issue 24), checked before
any work: on the command line (one ``error:`` line naming the option, the value and the
bound; the history named does not even exist, so a check made after opening it would say
so instead), in the Python functions behind it, in ``--help`` and in docs/method.md."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from flowstruct.cli import build_parser, main
from solver.core import limits

ROOT = Path(__file__).resolve().parents[3]
MISSING = "no_such_history.nc"
EPS_65 = [str(0.01 * k) for k in range(limits.MAX_EPS_VALUES + 1)]
ALPHAS = ",".join(str(1e-4 * (k + 1)) for k in range(limits.MAX_SWEEP_RUNS + 1))

CASES = [
    (["pdf", MISSING, "--out", "P", "--iterations", "1000000000"],
     f"--iterations 1000000000: expected an integer from 0 to {limits.MAX_ITERATIONS}"),
    (["pdf", MISSING, "--out", "P", "--bins", "1000000000"],
     "--bins 1000000000: expected an integer from 1 to 1000"),
    (["pdf", MISSING, "--out", "P", "--bins", "10", "1001"], "--bins 1001"),
    (["pdf", MISSING, "--out", "P", "--bins", "0"], "--bins 0"),
    (["pdf", MISSING, "--out", "P", "--eps-A", *EPS_65], "--eps-A: 65 values"),
    (["pdf", MISSING, "--out", "P", "--workers", "1000000"],
     "--workers 1000000: expected an integer from 1 to 256"),
    (["pdf", MISSING, "--out", "P", "--workers", "0"], "--workers 0"),
    (["pdf", MISSING, "--out", "P", "--threads-per-worker", "100000"],
     "--threads-per-worker 100000: expected an integer from 1 to 1024"),
    (["sweep", "dam_break_2d", "--param", "numerics.alpha=0.1", "--out-dir", "D",
      "--iterations", "1000000000"], "--iterations 1000000000"),
    (["sweep", "dam_break_2d", "--param", f"numerics.alpha={ALPHAS}", "--out-dir", "D"],
     "--param: 1001 runs"),
    (["structures", MISSING, "--out", "S", "--min-particles", "10000000000"],
     "--min-particles 10000000000: expected an integer from 1 to 1000000000"),
]


@pytest.mark.parametrize("argv,expected", CASES, ids=[f"{c[0][0]}-{i}" for i, c in
                                                       enumerate(CASES)])
def test_counts_over_their_bounds_are_one_line_before_any_work(tmp_path, capsys, argv,
                                                                expected):
    names = {"P": str(tmp_path / "p.nc"), "D": str(tmp_path / "d"),
             "S": str(tmp_path / "s.nc")}
    capsys.readouterr()
    assert main([names.get(a, a) for a in argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
    assert list(tmp_path.iterdir()) == []  # nothing started, nothing written


def _invariants():
    """A tiny normalised invariants Dataset (qr_pdf's input)."""
    q = xr.DataArray(np.array([0.1, -0.2]), dims="particle", attrs={"units": "1"})
    r = xr.DataArray(np.array([0.01, 0.0]), dims="particle", attrs={"units": "1"})
    return xr.Dataset({"Q": q, "R": r})


def test_the_python_functions_check_the_same_bounds():
    from flowstruct import qr_pdf, smooth_vgt
    from flowstruct.batch.reduce import make_client, reduce_histories

    with pytest.raises(ValueError, match="bins 1000000000: expected an integer from 1 to 1000"):
        reduce_histories(MISSING, bins=10**9)  # before the missing file is looked at
    with pytest.raises(ValueError, match="iterations 1000000000"):
        reduce_histories(MISSING, iterations=10**9)
    with pytest.raises(ValueError, match="bins 1000000000"):
        qr_pdf(_invariants(), bins=10**9)
    with pytest.raises(ValueError, match="bins: 10001 edges"):
        qr_pdf(_invariants(), bins=(np.linspace(-0.5, 1.0, 10001), np.linspace(-0.2, 0.2, 5)))
    assert float(qr_pdf(_invariants(), bins=(limits.MAX_BINS, 4)).sum()) > 0  # the bound itself
    with pytest.raises(ValueError, match="iterations 1000000000"):
        smooth_vgt(None, None, 0.5, iterations=10**9)  # before the tensor is looked at
    with pytest.raises(ValueError, match="n_workers 100000"):
        make_client(n_workers=100_000)
    with pytest.raises(ValueError, match="threads_per_worker 0"):
        make_client(n_workers=1, threads_per_worker=0)


def _help(command):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return " ".join(sub.format_help().split())


@pytest.mark.parametrize("command,options", [
    ("pdf", ["--iterations", "--bins", "--eps-A", "--workers", "--threads-per-worker"]),
    ("sweep", ["--iterations", "--bins", "--eps-A", "--workers", "--threads-per-worker",
               "--param"]),
    ("structures", ["--min-particles"]),
])
def test_help_states_every_bound(command, options):
    text = _help(command)
    for option in options:
        assert f"at most {limits.LIMITS[option][0]}" in text, (command, option)


def test_docs_table_is_the_limits_table():
    """docs/method.md's *Input bounds* table lists exactly solver.core.limits.LIMITS."""
    doc = (ROOT / "docs" / "method.md").read_text()
    section = doc[doc.index("## 8. Input bounds"):]
    rows = re.findall(r"^\| (.+?) \| (\d+) \| `(\w+)` \|$", section, flags=re.M)
    documented = {name: (int(bound), constant) for _, bound, constant in rows
                  for name in [constant]}
    expected = {constant: (bound, constant) for bound, constant in limits.LIMITS.values()}
    assert documented == expected
    for option, (bound, constant) in limits.LIMITS.items():
        assert getattr(limits, constant) == bound
        assert any(r[0].startswith(f"`{option}`") or r[0].startswith(option) for r in rows), \
            option
