"""Malformed scenes and overrides, generated from the bundled TOMLs, through the command line
in-process (solver.cli.main): each one is refused with exactly one ``error:`` line, a non-zero
exit code and no traceback, before any particle is made.

The cases are generated from a fixed seed, so a failure names a reproducible case id. A
mutation that is accidentally valid would start a run: the run itself is replaced by one that
fails the test at once (``no_run``), so the suite stays fast.
"""

from __future__ import annotations

import json
import os
import random
import re
import subprocess
import sys
from importlib import resources

import pytest

import solver.runner
from solver.cli import main
from solver.scene.keys import ARRAYS, TABLES, TOP
from solver.scene.toml_format import dump_toml, tomllib

SCENES = sorted(p.name[:-5] for p in resources.files("solver").joinpath("scenes").iterdir()
                if p.name.endswith(".toml"))
SEED = 20261218

#: Values of the wrong type for each kind of key (solver.scene.keys.Key.kind).
WRONG_TYPE = {
    "number": ["fast", True, [1.0, 2.0], {"a": 1}, "nan", "1e400"],
    "int": [1.5, "three", True, [3]],
    "bool": [1, "yes", [True]],
    "str": [3, [1], {"a": "b"}, True],
    "choice": ["no_such_choice", 7, ["wendland_c2"]],
    "vector": [1.0, ["a", "b"], [1.0], [1.0, 2.0, 3.0, 4.0], [[1.0], [2.0]], "1,2",
               ["nan", "nan"]],
    "bools": [True, [1, 0], ["x", "y"], [True]],
    "faces": ["-x", [], ["-q"], ["-x", "-x"], [1]],
}

#: Values out of range for keys with a range (wrong types are above).
OUT_OF_RANGE = {
    "dimension": [1, 4, 0, -2], "spacing": [0.0, -0.02, 1e300], "end_time": [0.0, -1.0],
    "output_interval": [0.0, -0.5, 1e-300], "neighbours": [1, 1e6, -3],
    "fluid.c_s": [0.0, -1.0], "fluid.rho0": [0.0, -1000.0], "fluid.gamma": [0.0],
    "fluid.viscosity": [-1e-3], "numerics.cfl": [0.0, 1.5, -0.1],
    "numerics.alpha": [-0.1], "numerics.dt": [0.0, -1e-4, 1e-300],
    "numerics.max_steps": [0, -5], "numerics.max_density_deviation": [-0.5],
    "numerics.precision": ["float16"], "kernel": ["gaussian"],
    "block.0.lower": [[-1e9, -1e9, -1e9]], "block.0.upper": [[1e9, 1e9, 1e9]],
}


def _data(name: str) -> dict:
    text = resources.files("solver").joinpath("scenes", f"{name}.toml").read_text()
    return tomllib.loads(text)


def _key_kinds(data: dict):
    """(dotted key, kind) of every value key the scene writes."""
    for key, fld in TOP.items():
        if key in data:
            yield key, fld.kind
    for table, section in TABLES.items():
        for key, fld in section.keys.items():
            if key in data.get(table, {}):
                yield f"{table}.{key}", fld.kind
    for array, section in ARRAYS.items():
        for i, item in enumerate(data.get(array, [])):
            for key, fld in section.keys.items():
                if key in item:
                    yield f"{array}.{i}.{key}", fld.kind


def _set(data: dict, dotted: str, value) -> None:
    parts, node = dotted.split("."), data
    for part in parts[:-1]:
        node = node[int(part)] if part.isdigit() else node.setdefault(part, {})
    node[parts[-1]] = value


def _delete(data: dict, dotted: str) -> None:
    parts, node = dotted.split("."), data
    for part in parts[:-1]:
        node = node[int(part)] if part.isdigit() else node[part]
    del node[parts[-1]]


def _required(data: dict):
    """Every required key the scene writes (removing one is an error)."""
    for key, fld in TOP.items():
        if fld.required and key in data:
            yield key
    yield "fluid.c_s"
    yield "domain.lower"
    yield "block.0.upper"


def _toml_cases(rng: random.Random):
    """(id, file bytes) of malformed scene files."""
    for name in SCENES:
        data = _data(name)
        kinds = list(_key_kinds(data))
        for key, kind in rng.sample(kinds, min(6, len(kinds))):
            value = rng.choice(WRONG_TYPE[kind])
            if kind == "str" and key == "description" and isinstance(value, str):
                continue
            mutated = _data(name)
            _set(mutated, key, value)
            yield f"{name}-type-{key}", dump_toml(mutated).encode()
        for key in _required(data):
            mutated = _data(name)
            try:
                _delete(mutated, key)
            except (KeyError, IndexError):
                continue
            yield f"{name}-missing-{key}", dump_toml(mutated).encode()
        text = resources.files("solver").joinpath("scenes", f"{name}.toml").read_bytes()
        at = rng.randrange(len(text))
        yield f"{name}-bytes", text[:at] + bytes([rng.choice([0xff, 0xc3, 0x80, 0xfe])]) + text[at:]
        yield f"{name}-truncated", text[: rng.randrange(1, len(text) // 2)] + b"\n[[[\n"
        yield f"{name}-unknown", text + b"\n[fluid_extra]\nc_s = 3\n"
    depth = 100_000
    yield "deep-array", b"dimension = " + b"[" * depth + b"]" * depth + b"\n"
    yield "deep-table", b"x = " + b"{a = " * 3000 + b"1" + b"}" * 3000 + b"\n"
    yield "utf16", "dimension = 2\n".encode("utf-16")
    yield "empty", b""
    yield "binary", bytes(range(256))


def _override_cases(rng: random.Random):
    """(id, scene, list of --set values) of bad overrides."""
    for key, values in OUT_OF_RANGE.items():
        for value in values:
            name = rng.choice(SCENES)
            text = dump_toml({"v": value}).split("=", 1)[1].strip()
            yield f"range-{key}={text}-{name}", name, [f"{key}={text}"]
    abuse = ["=", "spacing", "=0.1", "spacing==0.1", "nokey=1", "fluid=3", "fluid.c_s.x=1",
             "fluid.nope=1", "block.99.upper=[1, 2]", "block.x.upper=[1, 2]", "block=3",
             "block.0=3", "gravity.g=[1]", "gravity=1", "a.b.c.d.e=1", "numerics={}",
             "spacing=" + "[" * 5000 + "]" * 5000, "spacing=\udcff", "kernel=\x00",
             "end_time=1e308", "output_interval=1e-12", "numerics.dt=1e-12",
             "spacing=1e-7", "end_time=inf", "end_time=nan", "spacing=-inf",
             "domain.periodic=[true]", "wall.0.faces=[\"+w\"]", "tracers.radius=0.1",
             "inlet.speed=-1", "tracers.start=1e308"]
    for i, item in enumerate(abuse):
        yield f"set-{i}", rng.choice(SCENES), [item]


def _cases():
    rng = random.Random(SEED)
    return list(_toml_cases(rng)), list(_override_cases(rng))


TOML_CASES, OVERRIDE_CASES = _cases()


@pytest.fixture
def no_run(monkeypatch):
    """A scene that gets past every check would start a run: fail at once instead."""

    def started(*args, **kwargs):
        raise AssertionError("a malformed scene started a run")

    monkeypatch.setattr(solver.runner, "_run_to", started)


def _assert_one_error_line(code, captured):
    err = captured.err
    assert code not in (0, None), err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and re.match(r"error: \S", lines[0]), err
    assert captured.out == ""


def test_enough_cases():
    assert len(TOML_CASES) + len(OVERRIDE_CASES) >= 100


@pytest.mark.parametrize("case", TOML_CASES, ids=[c[0] for c in TOML_CASES])
def test_malformed_scene_file_is_one_error_line(case, tmp_path, capsys, no_run):
    _, content = case
    path = tmp_path / "scene.toml"
    path.write_bytes(content)
    out = tmp_path / "out.nc"
    code = main(["run", str(path), "--out", str(out), "--no-progress"])
    _assert_one_error_line(code, capsys.readouterr())
    assert code == 2
    assert not out.exists() and list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("case", OVERRIDE_CASES, ids=[c[0] for c in OVERRIDE_CASES])
def test_bad_override_is_one_error_line(case, tmp_path, capsys, no_run):
    _, name, sets = case
    out = tmp_path / "out.nc"
    argv = ["run", name, "--out", str(out), "--no-progress"]
    for item in sets:
        argv += ["--set", item]
    code = main(argv)
    _assert_one_error_line(code, capsys.readouterr())
    assert code == 2
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv,message", [
    (["--threads", "0"], "--threads 0"),
    (["--threads", "-3"], "--threads -3"),
    (["--threads", "100000"], "--threads 100000"),
    (["--summary-json", "/proc/no/such/summary.json"], "summary-json"),
    (["--backend", "cpu", "--set", "numerics.dt=1e-12"], "numerics.dt"),
])
def test_bad_run_options_are_refused_before_the_run(argv, message, tmp_path, capsys, no_run):
    out = tmp_path / "out.nc"
    code = main(["run", "dam_break_2d", "--out", str(out), "--no-progress", *argv])
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert message in captured.err
    assert not out.exists()


def test_out_that_is_a_folder_is_refused(tmp_path, capsys, no_run):
    code = main(["run", "dam_break_2d", "--out", str(tmp_path), "--no-progress"])
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert "is a folder" in captured.err


def test_summary_json_that_is_a_folder_is_refused(tmp_path, capsys, no_run):
    code = main(["run", "dam_break_2d", "--out", str(tmp_path / "o.nc"), "--summary-json",
                 str(tmp_path), "--no-progress"])
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert "summary-json" in captured.err


def test_scene_that_is_a_folder_is_refused(tmp_path, capsys, no_run):
    folder = tmp_path / "scene.toml"
    folder.mkdir()
    code = main(["run", str(folder), "--out", str(tmp_path / "o.nc"), "--no-progress"])
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert "scene.toml" in captured.err


def test_scene_over_the_size_bound_is_refused_unread(tmp_path, capsys, no_run):
    """A scene file over solver.core.limits.MAX_SCENE_BYTES (1 MB) is refused by its size."""
    from solver.core.limits import MAX_SCENE_BYTES

    path = tmp_path / "big.toml"
    path.write_bytes(b"# padding\n" * (MAX_SCENE_BYTES // 10 + 1))
    code = main(["run", str(path), "--out", str(tmp_path / "o.nc"), "--no-progress"])
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert code == 2 and f"{MAX_SCENE_BYTES}-byte bound" in captured.err


#: In a fresh interpreter (a regression would block on the FIFO or stream /dev/zero):
#: ``run`` and ``sweep`` on each scene path, printing [[status, stderr lines], ...].
_SPECIAL_SCRIPT = r"""
import contextlib, io, json, sys
import solver
from flowstruct.cli import main as flowstruct_main
out, rows = sys.argv[1], []
for scene in sys.argv[2:]:
    for call, argv in ((solver.main, ["run", scene, "--out", out + "/o.nc", "--no-progress"]),
                       (flowstruct_main, ["sweep", scene, "--param", "numerics.alpha=0.1,0.2",
                                          "--out-dir", out + "/sweep", "--no-progress"])):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rows.append([scene, call(argv), err.getvalue().strip().splitlines()])
print(json.dumps(rows))
"""


def test_scene_that_is_a_fifo_or_a_device_is_refused_at_once(tmp_path):
    """``run`` and ``sweep`` refuse a FIFO scene (whose open would wait for a writer
    forever) and /dev/zero (endless) before reading a byte."""
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-c", _SPECIAL_SCRIPT, str(tmp_path / "out"),
                           str(fifo), "/dev/zero"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(rows) == 4
    for scene, status, lines in rows:
        assert status == 2 and len(lines) == 1, (scene, status, lines)
        assert lines[0].startswith(f"error: {scene}: is a ") and "not a regular file" in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.nc"))


# ---- sizes checked before allocating (solver.preflight) -----------------------------------

@pytest.mark.parametrize("sets,available,key", [
    (["spacing=0.005"], 2**20, "'spacing': 0.005 gives about"),
    (["domain.upper=[100000.0, 100000.0]"], 2**34, "'domain': the domain at spacing"),
    (["output_interval=1e-12"], 2**40, "'output_interval': 1e-12 s"),
    (["end_time=1e308"], 2**40, "'output_interval'"),
    (["end_time=1e308", "output_interval=1e307"], 2**40, "'end_time': the largest stable step"),
    (["numerics.dt=1e-12"], 2**40, "'numerics.dt': the fixed numerics.dt = 1e-12 s needs"),
])
def test_sizes_are_checked_before_allocating(sets, available, key, tmp_path, capsys, no_run,
                                             monkeypatch):
    import solver.preflight

    monkeypatch.setattr(solver.preflight, "_available_memory", lambda: float(available))
    argv = ["run", "dam_break_2d", "--out", str(tmp_path / "o.nc"), "--no-progress"]
    for item in sets:
        argv += ["--set", item]
    code = main(argv)
    captured = capsys.readouterr()
    _assert_one_error_line(code, captured)
    assert code == 2 and f"error: dam_break_2d.toml: {key}" in captured.err


def test_a_step_cap_allows_a_long_fixed_step_run(no_run, capsys, tmp_path):
    # With numerics.max_steps the run stops at the cap, so it is not refused: it starts.
    with pytest.raises(AssertionError, match="started a run"):
        main(["run", "dam_break_2d", "--out", str(tmp_path / "o.nc"), "--no-progress",
              "--set", "numerics.dt=1e-12", "--set", "numerics.max_steps=10"])
