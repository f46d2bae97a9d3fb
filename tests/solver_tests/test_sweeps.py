"""The sweep generator (solver.backends.sweeps): a scheme's pair terms fused into one loop,
gathered or scattered, written to a file named by the hash of its text.

- the gather and the scatter of one tiny scheme (pressure, Morris's viscosity, XSPH,
  continuity) agree on a disordered periodic state of 64 particles, to 1e-13 of each
  output's largest value (the same terms summed in another order), and the scatter's
  antisymmetric terms conserve momentum (``sum_a m_a dv_a/dt = 0`` to round-off in the
  periodic box of fluid);
- the source of the generator's pieces (switches, channel sums, the acceleration's
  components, the rate groups) is what the module docstring says, on known schemes;
- the generator refuses what it cannot fuse;
- a generated module's file is ``<stem>_<first 16 hex of sha256(text)>.py`` in the sweep
  folder, holding the text; loading it again rewrites nothing, and a file of another text
  under that name is replaced.
"""

from __future__ import annotations

import hashlib
import sys

import numba
import numpy as np
import pytest
from test_pair_terms import developed_state, records

from solver.backends import sweeps
from solver.backends.cpu import pair_blocks
from solver.core import pair_terms as pt
from solver.core.jit import REGISTRY
from solver.core.schema import KIND_FLUID

#: A tiny scheme with every channel the scatter can fuse.
TINY = (pt.pressure, pt.morris_viscosity, pt.xsph, pt.continuity)
NU, XSPH_EPS = 1e-2, 0.3


# Generated and imported here (writing the source is cheap; numba compiles the loops below,
# which inline them, at their first call, and caches them).
TINY_GATHER = sweeps.sweep("tiny_gather", TINY)
TINY_SCATTER = sweeps.sweep("tiny_scatter", TINY, "scatter")


@numba.njit(cache=True)
def _gather(particles, kernel, c, neighbours, out):
    for a in range(particles.kind.shape[0]):
        TINY_GATHER(a, particles, kernel, c, None, neighbours, out)


@numba.njit(cache=True)
def _scatter(particles, kernel, c, neighbours, blocks, rows):
    for i in range(rows.shape[0]):
        TINY_SCATTER(rows[i], particles, kernel, c, None, neighbours, blocks, 0)


@pytest.fixture(scope="module")
def tiny_rates():
    """``(state, gathered (acceleration, xsph, drho), scattered likewise, fluid rows)``."""
    s = developed_state("taylor_green_2d")
    r = records(s)
    n, dim = s["position"].shape
    c = pt.Coefficients(r["kernel"].h, 0.0, 0.0, NU, 0.01 * r["kernel"].h ** 2, XSPH_EPS,
                        0.0, (0.0, 0.0, 0.0), True)
    gathered = (np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n))
    _gather(r["particles"], r["kernel"], c, r["neighbours"], gathered)
    rows = np.flatnonzero(s["kind"] == KIND_FLUID)
    blocks = pair_blocks(rows, n, dim, np.float64, layers=1, continuity=True)
    _scatter(records(s)["particles"], r["kernel"], c, r["neighbours"], blocks, rows)
    scattered = (np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n))
    scattered[0][rows] = blocks.acceleration[0]
    scattered[1][rows] = XSPH_EPS * blocks.xsph[0]  # the scatter leaves eps to the shell
    scattered[2][rows] = blocks.drho[0]
    return s, gathered, scattered, rows


def test_gather_and_scatter_of_one_scheme_agree(tiny_rates):
    s, gathered, scattered, rows = tiny_rates
    assert rows.size == s["kind"].size == 64
    for name, g, h in zip(("acceleration", "xsph", "drho"), gathered, scattered):
        scale = np.abs(g).max()
        assert scale > 0.0, name  # every channel summed something
        np.testing.assert_allclose(h, g, rtol=0.0, atol=1e-13 * scale, err_msg=name)


def test_the_antisymmetric_terms_conserve_momentum(tiny_rates):
    s, gathered, scattered, _ = tiny_rates
    for rates in (gathered, scattered):
        momentum = (s["mass"][:, None] * rates[0]).sum(axis=0)
        scale = (s["mass"][:, None] * np.abs(rates[0])).sum()
        assert np.all(np.abs(momentum) <= 1e-13 * scale)


def test_a_sweep_is_registered_for_the_cuda_target_under_its_name(tiny_rates):
    assert "tiny_gather" in REGISTRY and "tiny_scatter" in REGISTRY
    assert REGISTRY["tiny_gather"].__name__ == "tiny_gather"


# ---- the pieces of the source ---------------------------------------------------------


def test_switches():
    assert sweeps.switched(pt.pressure) is None
    assert sweeps.switched(pt.xsph) == "xsph_on(c)"
    assert sweeps.switched(pt.xsph, fluid_test=True) == "xsph_on(c) and fluid_b"
    assert sweeps.switched(pt.delta_diffusion, fluid_test=True) == "rate_on(c) and fluid_b"


def test_calls_and_the_swapped_call():
    assert sweeps.call(pt.pressure) == "pressure_value(sa, sb, pair, c, fields)"
    assert sweeps.call(pt.continuity, True) == "continuity_value(sb, sa, swapped, c, fields)"


def test_channel_sums_under_their_switches():
    assert sweeps.channel_lines(pt.PAPER, "gradient", "cx") == [
        "cx = pressure_value(sa, sb, pair, c, fields)",
        "if monaghan_on(c):",
        "    cx += monaghan_av_value(sa, sb, pair, c, fields)"]
    # a switched first term starts its register at zero
    assert sweeps.channel_lines(pt.PAPER, "xsph", "xw") == [
        "xw = 0.0", "if xsph_on(c) and fluid_b:", "    xw = xsph_value(sa, sb, pair, c, fields)"]
    assert sweeps.channel_lines(pt.PAPER, "vector", "e0, e1, e2") == []
    assert sweeps.vector_add("e0, e1, e2", "f(x)") == \
        "t0, t1, t2 = f(x); e0 += t0; e1 += t1; e2 += t2"


def test_the_acceleration_combines_the_channels_present():
    assert sweeps.combination((pt.pressure,), 0, "m_b") == "m_b * (g * d0)"
    assert sweeps.combination(pt.PAPER, 1, "m_b") == "m_b * (g * d1 + lv * u1)"
    assert sweeps.combination(pt.CORRECTED, 2, "-m_a") == "-m_a * (g * d2 + lv * u2 + e2)"
    assert sweeps.combination((pt.xsph, pt.continuity), 0, "m_b") is None


def test_rate_groups_are_runs_of_one_switch():
    assert sweeps.rate_groups(pt.DELTA) == [(pt.rate_on, [pt.continuity, pt.delta_diffusion])]
    assert sweeps.rate_groups(pt.PAPER) == []


def test_a_gather_writes_only_its_outputs():
    source = sweeps.render("rate_only", pt.DELTA_RATE, "gather", outputs=(None, None, "drho"))
    assert "def rate_only(a, particles, kernel, c, fields, neighbours, drho):" in source
    assert "drho[a] = rate" in source
    assert "acceleration" not in source.split('"""')[-1] and "xsph_eps" not in source
    default = sweeps.render("paper_gather", pt.PAPER, "gather")
    assert "neighbours, out):" in default
    for line in ("out[0][a, 0] = f0", "out[1][a, 1] = c.xsph_eps * s1"):
        assert line in default
    assert "rate" not in default.split("for j in range")[1].replace("rate = 0.0", "")


@pytest.mark.parametrize("scheme", ["PAPER", "DELTA", "DELTA_ANTUONO", "CORRECTED"])
def test_every_scheme_renders_valid_python_in_each_form_it_has(scheme):
    terms = getattr(pt, scheme)
    forms = ["gather"] if any(t.symmetry == pt.GATHER_ONLY for t in terms) else [
        "gather", "scatter"]
    for form in forms:
        source = sweeps.render(f"{scheme.lower()}_{form}", terms, form)
        compile(source, f"<{scheme} {form}>", "exec")
        assert source.startswith(f'"""Generated by solver.backends.sweeps from the pair terms '
                                 f'of {", ".join(t.name for t in terms)}: do not edit."""')
        assert ("blocks, layer):" in source) == (form == "scatter")


def test_what_cannot_be_fused_is_refused():
    with pytest.raises(ValueError, match="form must be 'gather' or 'scatter'"):
        sweeps.render("x", TINY, "both")
    odd_rate = pt.PairTerm("odd_rate", pt.continuity_value, "rate", pt.ANTISYMMETRIC,
                           pt.rate_on, False)
    with pytest.raises(ValueError, match="a rate term must be symmetric"):
        sweeps.render("x", (pt.pressure, odd_rate), "scatter")
    sweeps.render("x", (pt.pressure, odd_rate), "gather")  # gathered, any term runs


# ---- the generated file ---------------------------------------------------------------


def test_the_sweep_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SOLVER_SWEEP_DIR", str(tmp_path / "mine"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert sweeps.sweep_folder() == tmp_path / "mine"
    monkeypatch.delenv("SOLVER_SWEEP_DIR")
    assert sweeps.sweep_folder() == tmp_path / "numba" / "sweeps"


def test_a_module_is_named_by_the_hash_of_its_text_and_written_once(monkeypatch, tmp_path):
    monkeypatch.setenv("SOLVER_SWEEP_DIR", str(tmp_path))
    source = f"VALUE = 3  # {tmp_path}\n"  # a text no other test loads
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    name = f"solver_sweep_probe_{digest}"
    monkeypatch.delitem(sys.modules, name, raising=False)
    module = sweeps.load_module("solver_sweep_probe", source)
    path = tmp_path / f"{name}.py"
    assert module.__name__ == name and module.VALUE == 3
    assert path.read_text() == source
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no scratch file left
    assert sweeps.load_module("solver_sweep_probe", source) is module  # imported once

    # another process (here: a fresh import) finds the file and does not write it again
    stamp = path.stat().st_mtime_ns
    path.chmod(0o444)
    monkeypatch.delitem(sys.modules, name)
    again = sweeps.load_module("solver_sweep_probe", source)
    assert again is not module and again.VALUE == 3
    assert path.stat().st_mtime_ns == stamp

    # a damaged file under the name is replaced by the text
    path.chmod(0o644)
    path.write_text("VALUE = 4\n")
    monkeypatch.delitem(sys.modules, name)
    assert sweeps.load_module("solver_sweep_probe", source).VALUE == 3
    assert path.read_text() == source


def test_another_text_is_another_file(monkeypatch, tmp_path):
    monkeypatch.setenv("SOLVER_SWEEP_DIR", str(tmp_path))
    for value in (5, 6):
        source = f"VALUE = {value}  # {tmp_path}\n"
        digest = hashlib.sha256(source.encode()).hexdigest()[:16]
        monkeypatch.delitem(sys.modules, f"solver_sweep_probe_{digest}", raising=False)
        assert sweeps.load_module("solver_sweep_probe", source).VALUE == value
        assert (tmp_path / f"solver_sweep_probe_{digest}.py").read_text() == source
    assert len(list(tmp_path.glob("solver_sweep_probe_*.py"))) == 2
