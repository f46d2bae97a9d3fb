"""Fuzz suite: malformed and hostile particle histories, each refused with one clear line.

A small valid 3D history (the solver's HistoryWriter: a 5x5x5 lattice in solid-body
rotation, 3 frames) is read into a plain description (dims, variables, attributes),
mutated (each defect of the reliability issue, random dtype swaps, dropped variables and
attributes, NaN/inf and huge values, truncated and corrupted files) and written back with
netCDF4. Every mutant goes through ``open_history`` (a HistoryFormatError naming the
problem and the file) and through the command line in-process (``flowstruct.cli.main``):
exit status 2, one ``error:`` line on stderr naming the problem, no traceback, the input
unchanged and nothing written over it.

The values the analysis cannot use (issue 24: a smoothing length whose neighbour grid would
be absurd, a wrong-length ``periodic``, zero density, no fluid, no finite position, every
particle at one point) are refused by ``open_history`` (eager and lazy) and by
``export-vtk``; inputs that are not regular files (a FIFO, ``/dev/zero``, a folder, a glob
of them) are refused by every command before anything opens them: in a subprocess with a
timeout, so that a regression fails instead of hanging.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys

import netCDF4
import numpy as np
import pytest

from flowstruct import HistoryFormatError, open_history
from flowstruct.cli import main
from solver.core import schema
from solver.core.history import HistoryWriter
from solver.core.netcdf_lock import holding_netcdf_lock

SIDE, SPACING, H, N_FRAMES = 5, 0.1, 0.13, 3
N = SIDE ** 3
PER_FRAME = ("x", "y", "z", "vx", "vy", "vz", "density", "pressure")


def lattice_frames():
    """Frames of a rigid rotation about z of a lattice inside the unit box."""
    axis = 0.3 + SPACING * np.arange(SIDE)
    points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    centre = points.mean(axis=0)
    for k in range(N_FRAMES):
        position = points + 1e-3 * k
        r = position - centre
        velocity = np.stack([-r[:, 1], r[:, 0], np.zeros(N)], -1)
        yield 0.01 * k, position, velocity, np.full(N, 1000.0), np.zeros(N)


def solver_attrs():
    return {
        "scene": "fuzz_box", "kernel": "wendland_c2", "dimension": 3, "spacing": SPACING,
        "smoothing_length": H, "neighbours": 55.0, "rho0": 1000.0, "c_s": 20.0,
        "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.0, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False, False), "domain_lower": (0.0, 0.0, 0.0),
        "domain_upper": (1.0, 1.0, 1.0), "precision": "float64",
        "code_version": "fuzz", "scene_toml": 'name = "fuzz_box"\n',
    }


def write_solver_history(path, kind=None):
    with HistoryWriter(path, particle_id=np.arange(N), mass=np.full(N, 1.0),
                       kind=np.zeros(N, np.int8) if kind is None else kind, dimension=3,
                       attrs=solver_attrs()) as writer:
        for frame in lattice_frames():
            writer.write_frame(*frame)
    return path


@holding_netcdf_lock
def read_description(path):
    """The file as {"dims", "vars": {name: {"dims", "data", "attrs"}}, "attrs"}."""
    with netCDF4.Dataset(path) as nc:
        nc.set_auto_mask(False)
        variables = {}
        for name, var in nc.variables.items():
            attrs = {k: var.getncattr(k) for k in var.ncattrs()}
            variables[name] = {"dims": var.dimensions, "data": np.array(var[:]),
                               "fill": attrs.pop("_FillValue", None), "attrs": attrs}
        return {"unlimited": {schema.OBS_DIM}, "vars": variables,
                "attrs": {k: nc.getncattr(k) for k in nc.ncattrs()}}


@holding_netcdf_lock
def write_description(desc, path, fletcher32=False):
    """Write a (mutated) description as a netCDF-4 file, sizes taken from the data."""
    with netCDF4.Dataset(path, "w") as nc:
        sizes = {}
        for var in desc["vars"].values():
            sizes.update(zip(var["dims"], np.shape(var["data"])))
        for dim, size in sizes.items():
            nc.createDimension(dim, None if dim in desc["unlimited"] else size)
        for name, var in desc["vars"].items():
            data = np.asarray(var["data"])
            fill = var["fill"] if data.dtype.kind == "f" else None
            v = nc.createVariable(name, data.dtype, var["dims"], fill_value=fill,
                                  fletcher32=fletcher32)
            v.setncatts(var["attrs"])
            if data.size:
                v[...] = data
        nc.setncatts(desc["attrs"])
    return path


# -- the mutations: (id, change(desc) or change(path), expected words in the message) ------


def _set_var(name, change):
    def mutate(desc):
        desc["vars"][name]["data"] = change(np.array(desc["vars"][name]["data"]))
    return mutate


def _set_attr(name, value):
    def mutate(desc):
        desc["attrs"][name] = value
    return mutate


def _at(frame, particle, value):
    def change(a):
        a[frame, particle] = value
        return a
    return change


def _drop_var(name):
    def mutate(desc):
        del desc["vars"][name]
    return mutate


def _drop_attr(name):
    def mutate(desc):
        del desc["attrs"][name]
    return mutate


def _dtype(name, dtype):
    def mutate(desc):
        var = desc["vars"][name]
        with np.errstate(all="ignore"):
            var["data"] = np.nan_to_num(var["data"]).astype(dtype)
    return mutate


def _empty(dim):
    def mutate(desc):
        for var in desc["vars"].values():
            if dim in var["dims"]:
                axis = var["dims"].index(dim)
                var["data"] = np.take(var["data"], [], axis=axis)
        desc["unlimited"].add(dim)
    return mutate


def _time_rows(change):
    def mutate(desc):
        t = np.array(desc["vars"]["time"]["data"])
        desc["vars"]["time"]["data"] = change(t)
    return mutate


def _row(k, value):
    def change(t):
        t[k, ...] = value  # time(obs), or time(obs, trajectory) in legacy files
        return t
    return change


NAMED = [
    ("zero-frames", _empty(schema.OBS_DIM), "'obs' (no frames)"),
    ("zero-particles", _empty(schema.TRAJECTORY_DIM), "'trajectory' (no particles)"),
    ("dimension-array", _set_attr("dimension", np.array([3, 3])), "'dimension'"),
    ("dimension-4", _set_attr("dimension", 4), "'dimension'"),
    ("dimension-text", _set_attr("dimension", "3"), "'dimension'"),
    ("dimension-2-with-z", _set_attr("dimension", 2), "dimension is 2"),
    ("time-backwards", _time_rows(_row(2, 0.005)), "'time'"),
    ("time-equal", _time_rows(_row(1, 0.0)), "'time'"),
    ("time-nan", _time_rows(_row(1, np.nan)), "'time'"),
    ("time-inf", _time_rows(_row(2, np.inf)), "'time'"),
    ("duplicate-ids", _set_var("trajectory", lambda a: np.where(a == 7, 3, a)), "repeated"),
    ("unknown-kind", _set_var("kind", lambda a: np.where(np.arange(a.size) == 4, 7, a)
                              .astype(np.int8)), "'kind'"),
    ("kind-inlet-code", _set_var("kind", lambda a: np.full_like(a, schema.KIND_INLET)),
     "'kind'"),
    ("negative-mass", _set_var("mass", lambda a: -a), "'mass'"),
    ("zero-mass-fluid", _set_var("mass", lambda a: 0 * a), "'mass'"),
    ("nan-mass", _set_var("mass", lambda a: np.where(np.arange(a.size) == 9, np.nan, a)),
     "'mass'"),
    ("inf-mass", _set_var("mass", lambda a: a * np.inf), "'mass'"),
    ("h-huge", _set_attr("smoothing_length", 1e3), "'smoothing_length'"),
    ("h-tiny", _set_attr("smoothing_length", 1e-14), "'smoothing_length'"),
    ("h-zero", _set_attr("smoothing_length", 0.0), "'smoothing_length'"),
    ("h-negative", _set_attr("smoothing_length", -0.13), "'smoothing_length'"),
    ("h-nan", _set_attr("smoothing_length", np.nan), "'smoothing_length'"),
    ("h-inf", _set_attr("smoothing_length", np.inf), "'smoothing_length'"),
    ("h-array", _set_attr("smoothing_length", np.array([0.1, 0.2])), "'smoothing_length'"),
    ("h-text", _set_attr("smoothing_length", "0.13"), "'smoothing_length'"),
    ("kernel-unknown", _set_attr("kernel", "quintic"), "'kernel'"),
    ("domain-nan", _set_attr("domain_lower", np.array([0.0, np.nan, 0.0])), "'domain_lower'"),
    ("domain-inverted", _set_attr("domain_upper", np.array([-1.0, 1.0, 1.0])), "domain_upper"),
    ("domain-short", _set_attr("domain_upper", np.array([1.0, 1.0])), "'domain_upper'"),
    ("feature-type", _set_attr("featureType", "point"), "featureType"),
    ("x-units", lambda d: d["vars"]["x"]["attrs"].update(units="km"), "units"),
]
for frame in range(N_FRAMES):  # one flipped exponent bit: 1e308; first, middle, last frame
    NAMED.append((f"x-1e308-frame{frame}", _set_var("x", _at(frame, 5, 1.3e308)), "'x'"))
    NAMED.append((f"z-outside-frame{frame}", _set_var("z", _at(frame, 2, -40.0)), "'z'"))
    NAMED.append((f"vy-inf-frame{frame}", _set_var("vy", _at(frame, 1, -np.inf)), "'vy'"))
    NAMED.append((f"density-huge-frame{frame}", _set_var("density", _at(frame, 0, 1e35)),
                  "'density'"))
    NAMED.append((f"pressure-1e300-frame{frame}", _set_var("pressure", _at(frame, 3, 1e300)),
                  "'pressure'"))



def _positions(change):
    def mutate(desc):
        for name in ("x", "y", "z"):
            desc["vars"][name]["data"] = change(np.array(desc["vars"][name]["data"]))
    return mutate


#: The values the analysis refused but open_history took (issue 24).
VALUE_CASES = [
    ("h-grid-too-fine", _set_attr("smoothing_length", 1e-9), "MAX_GRID_CELLS"),
    ("periodic-short", _set_attr("periodic", np.array([0, 0], np.int8)), "'periodic'"),
    ("density-zero", _set_var("density", lambda a: 0.0 * a), "'density'"),
    ("density-negative-one", _set_var("density", _at(N_FRAMES - 1, 4, -1.0)), "'density'"),
    ("walls-only", _set_var("kind", lambda a: np.ones_like(a)), "'kind'"),
    ("positions-all-nan", _positions(lambda a: np.full_like(a, np.nan)),
     "no particle has a finite position"),
    ("positions-one-point", _positions(lambda a: np.full_like(a, 0.5)), "at one point"),
]
NAMED += VALUE_CASES

REQUIRED_VARS = [s.name for s in schema.variables_for(3, False)]
WRONG_DTYPES = {"trajectory": ["float64", "int32", "int8"], "time": ["float32", "int64"],
                "kind": ["int64", "float32", "uint8"], "mass": ["int32", "int64"],
                **{name: ["int16", "int64", "uint8", "int32"] for name in PER_FRAME}}


def random_mutations(seed=20261218, n_dtype=30):
    """Random dtype swaps, every variable and required attribute dropped, NaN/inf."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n_dtype):
        name = str(rng.choice(sorted(WRONG_DTYPES)))
        dtype = str(rng.choice(WRONG_DTYPES[name]))
        cases.append((f"dtype-{i}-{name}-{dtype}", _dtype(name, dtype), f"'{name}'"))
    for name in REQUIRED_VARS:
        cases.append((f"drop-var-{name}", _drop_var(name), f"'{name}'"))
    for name in schema.REQUIRED_FILE_ATTRIBUTES:
        cases.append((f"drop-attr-{name}", _drop_attr(name), name))
    for i in range(12):
        name = str(rng.choice(PER_FRAME))
        frame, particle = int(rng.integers(N_FRAMES)), int(rng.integers(N))
        value = float(rng.choice([np.inf, -np.inf, 1e300, -1e301]))
        cases.append((f"inject-{i}-{name}", _set_var(name, _at(frame, particle, value)),
                      f"'{name}'"))
    return cases


def _truncate(fraction):
    def damage(path):
        size = os.path.getsize(path)
        with open(path, "r+b") as f:
            f.truncate(int(size * fraction))
    return damage


def _garbage(content):
    def damage(path):
        with open(path, "wb") as f:
            f.write(content)
    return damage


@holding_netcdf_lock
def _claim_billion(path):
    """Particles on an unlimited dimension, extended to 1e9 by one far write: the header
    claims 1e9 particles, the file holds a few kB."""
    desc = read_description(path)
    desc["unlimited"] = {schema.OBS_DIM, schema.TRAJECTORY_DIM}
    write_description(desc, path)
    with netCDF4.Dataset(path, "r+") as nc:
        nc["trajectory"][10**9 - 1] = 10**9


def _flip_chunk_byte(path):
    """Rewrite with fletcher32 checksums, then flip one byte inside x's data."""
    desc = read_description(path)
    marker = 0.123456789012345
    desc["vars"]["x"]["data"][1, 10] = marker
    write_description(desc, path, fletcher32=True)
    data = bytearray(path.read_bytes())
    at = data.find(np.float64(marker).tobytes())
    assert at > 0
    data[at + 2] ^= 0x5A
    path.write_bytes(bytes(data))


FILE_DAMAGE = [(f"truncated-{f}", _truncate(f), "") for f in (0.0, 0.05, 0.3, 0.6, 0.9, 0.99)]
FILE_DAMAGE += [
    ("garbage-bytes", _garbage(bytes(range(256)) * 8), "netCDF"),
    ("text-file", _garbage(b"time,x,y\n0,1,2\n"), "netCDF"),
    ("not-utf8", _garbage(b"\xff\xfe\x00bad\x80" * 50), "netCDF"),
    ("billion-particles", _claim_billion, "trajectory"),
    ("fletcher32-mismatch", _flip_chunk_byte, "'x'"),
]

ALL_CASES = NAMED + random_mutations()
COMMANDS = ("analyse", "pdf", "export-vtk")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    path = write_solver_history(folder / "solver.nc")
    return read_description(path), path


def _digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest() if os.path.exists(path) else None


#: A plain progress line (solver.core.progress.LogProgress): "analyse:  33% (1/3 frame), ...".
PROGRESS_LINE = re.compile(r"^[\w-]+: +\d+% \(")


def run_cli(command, path, out_dir, capsys):
    """``flowstruct COMMAND`` on ``path`` in-process: (status, stderr lines)."""
    args = {"analyse": ["analyse", str(path), "--out-dir", str(out_dir), "--no-figures"],
            "pdf": ["pdf", str(path), "--out", str(out_dir / "pdf.nc"), "--no-progress",
                    "--bins", "8"],
            "export-vtk": ["export-vtk", str(path), "--out", str(out_dir), "--no-progress",
                           "--fields", "velocity,Q"]}[command]
    capsys.readouterr()
    status = main(args)
    # A command's progress lines (solver.core.progress, plain in a log) may come before
    # the error: the refusal itself is still one line.
    return status, [line for line in capsys.readouterr().err.strip().splitlines()
                    if not PROGRESS_LINE.match(line)]


def assert_refused(path, expected, command, tmp_path, capsys):
    """open_history and the command refuse ``path`` with one line; the input survives."""
    before = _digest(path)
    with pytest.raises(HistoryFormatError) as info:
        open_history(path, chunks=None)
    message = str(info.value)
    assert str(path) in message and expected in message and "\n" not in message
    out_dir = tmp_path / "out"
    status, lines = run_cli(command, path, out_dir, capsys)
    assert status == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert expected in lines[0] and "Traceback" not in lines[0]
    assert _digest(path) == before  # nothing written over the input
    if out_dir.exists():
        assert not any(p.suffix == ".nc" for p in out_dir.iterdir()), list(out_dir.iterdir())


def test_the_base_history_is_analysed_by_every_command(base, tmp_path, capsys):
    _, path = base
    for command in COMMANDS:
        status, lines = run_cli(command, path, tmp_path / command, capsys)
        assert status == 0, lines


@pytest.mark.parametrize("index", range(len(ALL_CASES)), ids=[c[0] for c in ALL_CASES])
def test_mutated_history_is_refused(base, tmp_path, capsys, index):
    _, mutate, expected = ALL_CASES[index]
    desc = copy.deepcopy(base[0])
    mutate(desc)
    path = write_description(desc, tmp_path / "mutant.nc")
    assert_refused(path, expected, COMMANDS[index % len(COMMANDS)], tmp_path, capsys)


@pytest.mark.parametrize("index", range(len(FILE_DAMAGE)), ids=[c[0] for c in FILE_DAMAGE])
def test_damaged_file_is_refused(base, tmp_path, capsys, index):
    _, damage, expected = FILE_DAMAGE[index]
    path = tmp_path / "damaged.nc"
    shutil.copy(base[1], path)
    damage(path)
    assert_refused(path, expected, COMMANDS[index % len(COMMANDS)], tmp_path, capsys)


@pytest.mark.parametrize("index", range(len(VALUE_CASES)), ids=[c[0] for c in VALUE_CASES])
def test_unusable_values_are_refused_lazily_and_by_export_vtk(base, tmp_path, capsys, index):
    """The six cases of issue 24 through a lazy open_history and export-vtk (the eager open
    and one command per case: test_mutated_history_is_refused)."""
    _, mutate, expected = VALUE_CASES[index]
    desc = copy.deepcopy(base[0])
    mutate(desc)
    path = write_description(desc, tmp_path / "mutant.nc")
    with pytest.raises(HistoryFormatError, match=expected.replace("(", r"\(")):
        open_history(path, chunks={"time": 1}).close()
    status, lines = run_cli("export-vtk", path, tmp_path / "vtk", capsys)
    assert status == 2 and len(lines) == 1 and expected in lines[0], lines
    assert not (tmp_path / "vtk").exists() or not any((tmp_path / "vtk").iterdir())


def test_datasets_from_elsewhere_get_the_same_checks(tmp_path):
    """from_arrays' and readers' Datasets: export_vtk's derived fields refuse what
    open_history refuses (here without a declared domain: the grid over the particles)."""
    from flowstruct import from_arrays
    from flowstruct.export.vtk import export_vtk

    points = np.random.default_rng(1).random((2, 50, 3))
    cases = [({"smoothing_length": 1e-9}, "MAX_GRID_CELLS"),
             ({"periodic": np.array([1, 0], np.int8)}, "'periodic'"),
             ({"kind": np.ones(50, np.int8)}, "'kind'"),
             ({"density": np.zeros((2, 50))}, "'density'"),
             ({"position": np.full((2, 50, 3), np.nan)}, "no particle has a finite"),
             ({"position": np.ones((2, 50, 3))}, "at one point")]
    for change, expected in cases:
        given = {"position": points, "velocity": np.zeros((2, 50, 3)), "mass": 1.0,
                 "density": np.full((2, 50), 1000.0), "smoothing_length": 0.1, **change}
        ds = from_arrays(**given)
        with pytest.raises(HistoryFormatError, match=expected):
            export_vtk(ds, tmp_path / "vtk", fields="Q", progress=False)
        assert not any((tmp_path / "vtk").glob("*.vtu"))


#: Run in a fresh interpreter: every command on each input that is not a regular file,
#: printing {input: [[status, stderr lines], ...]} as JSON.
_SPECIAL_SCRIPT = r"""
import contextlib, io, json, sys
from flowstruct import open_history
from flowstruct.cli import main
out, base = sys.argv[1], sys.argv[2]
results = {}
for target in sys.argv[3:]:
    rows = []
    try:
        open_history(target)
        rows.append(["opened", []])
    except (ValueError, OSError) as error:
        rows.append([type(error).__name__, [str(error)]])
    for argv in (["analyse", target, "--out-dir", out + "/a", "--no-figures"],
                 ["pdf", base, target, "--out", out + "/p.nc", "--no-progress"],
                 ["export-vtk", target, "--out", out + "/v", "--no-progress"],
                 ["structures", target, "--out", out + "/s.nc", "--no-figure"]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            status = main(argv)
        rows.append([status, err.getvalue().strip().splitlines()])
    results[target] = rows
print(json.dumps(results))
"""


def test_inputs_that_are_not_regular_files_are_refused_unopened(base, tmp_path):
    """A FIFO (which blocks whoever opens it until a writer comes), /dev/zero (endless), a
    folder holding only a FIFO and a glob matching a FIFO: every entry point refuses each
    one at once, with one line (a regression hangs: the timeout fails it)."""
    fifo = tmp_path / "pipe.nc"
    os.mkfifo(fifo)
    folder = tmp_path / "run"
    folder.mkdir()
    os.mkfifo(folder / "frame_0000.nc")
    targets = [str(fifo), "/dev/zero", str(folder), str(tmp_path / "pip*.nc")]
    done = subprocess.run([sys.executable, "-c", _SPECIAL_SCRIPT, str(tmp_path / "out"),
                           str(base[1]), *targets], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads(done.stdout.strip().splitlines()[-1])
    for target in targets:
        (kind, message), *commands = results[target]
        assert kind in ("HistoryFormatError", "FileNotFoundError", "ValueError"), (target, kind)
        for status, lines in commands:
            assert status == 2 and len(lines) == 1 and lines[0].startswith("error: "), \
                (target, status, lines)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.nc"))


_API_SCRIPT = r"""
import sys
from flowstruct.io.readers import open_dualsphysics, open_pysph
from flowstruct.export.vtk import write_xdmf
fifo, pattern = sys.argv[1], sys.argv[2]
for call in (lambda: open_pysph(pattern), lambda: write_xdmf(fifo, fifo + ".xdmf"),
             lambda: open_dualsphysics(pattern, kernel="wendland_c2", spacing=0.01)):
    try:
        call()
        print("accepted")
    except ValueError as error:
        print(type(error).__name__, error)
"""


def test_readers_and_xdmf_refuse_a_fifo_unopened(tmp_path):
    """The readers' own file lists (a glob) and write_xdmf: the same refusal, at once."""
    fifo = tmp_path / "out_00000.hdf5"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-c", _API_SCRIPT, str(fifo),
                           str(tmp_path / "out_*.hdf5")], capture_output=True, text=True,
                          timeout=120)
    lines = done.stdout.strip().splitlines()
    assert done.returncode == 0 and len(lines) == 3, done.stderr[-2000:]
    assert all(line.startswith(f"HistoryFormatError {fifo}: is a FIFO") for line in lines), lines


def test_there_are_at_least_100_hostile_histories():
    assert len(ALL_CASES) + len(FILE_DAMAGE) >= 100
