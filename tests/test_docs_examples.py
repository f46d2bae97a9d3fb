"""Every example of the README and the documentation's guide runs, so that none goes stale.

Each page's fenced blocks run in page order in a fresh folder: ```python blocks in one
namespace per page, and in ```bash blocks every ``flowstruct ...`` or
``python -m solver ...`` line, in this process (flowstruct.cli.main), its exit status
asserted 0. Other shell lines (pip, pytest) are the set-up commands .ci/run runs itself.

Tiny sizes: a run of a bundled scene (``flowstruct run``/``sweep``, ``solver.load_scene``)
gets the coarse spacing and short end time of :data:`TINY` on top of what the page says,
so a page may show a realistic size and still be checked in seconds.

A page marks a block it cannot run here on the line above its fence:
``<!-- docs-test: skip: REASON -->`` (say why: a GPU, another code's output), or
``<!-- docs-test: slow -->`` for a block run only by ``pytest -m slow`` (a
dask.distributed cluster of processes). The README's blocks that cannot run are listed
in :data:`README_SKIPS` (the README carries no markers).
"""

from __future__ import annotations

import glob
import itertools
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "docs" / "getting_started.md",
         *sorted((ROOT / "docs" / "guide").glob("*.md"))]

#: Bundled scene -> the overrides that make any run of it tiny (spacing floor, end time cap).
TINY = {
    "dam_break_2d": {"spacing": 0.1, "end_time": 0.1, "output_interval": 0.05},
    "dam_break_3d": {"spacing": 0.15, "end_time": 0.1, "output_interval": 0.05},
    "still_water_2d": {"spacing": 0.1, "end_time": 0.1, "output_interval": 0.05},
    "still_water_3d": {"spacing": 0.1, "end_time": 0.1, "output_interval": 0.05},
    "taylor_green_2d": {"spacing": 0.1, "end_time": 0.1, "output_interval": 0.05},
    "test_case_1": {"spacing": 0.2, "end_time": 0.2, "output_interval": 0.1},
    "test_case_2_3": {"spacing": 0.1, "end_time": 0.6, "output_interval": 0.1},
}

#: README blocks that cannot run here (a substring of the block -> why).
README_SKIPS = {
    "pip install": "the set-up commands: .ci/run runs them on a fresh clone",
    "my_scene.toml": "the README names a scene file of the reader's own",
    "runs/*.nc": "needs a folder of the reader's histories (docs/guide/sweeps.md runs it)",
    "run_sweep(": "a dask.distributed sweep (docs/guide/sweeps.md runs it under -m slow)",
    "flowstruct sweep": "a dask.distributed sweep (docs/guide/sweeps.md runs it under -m slow)",
    "marked_fluid_ids": "needs a history with tracers (docs/guide/lagrangian.md runs it)",
    "core = flowstruct.pick_core": "needs a developed pool (docs/guide/lagrangian.md runs it)",
    "open_pysph(": "needs PySPH's output (tests/flowstruct_tests read the fixtures)",
    "open_dualsphysics(": "needs DualSPHysics' output (tests/flowstruct_tests read the fixtures)",
    "CaseDambreak_out": "needs DualSPHysics' and PySPH's output (docs/guide/other_codes.md)",
    "labels = flowstruct.label_structures": "docs/guide/structures.md runs it",
    "FLOWSTRUCT_NOTEBOOK_SPACING": "runs a notebook at a larger size",
}

MARKER = re.compile(r"<!--\s*docs-test:\s*(skip|slow)\s*:?\s*(.*?)\s*-->")
FENCE = re.compile(r"^```(\w*)\s*$")
COMMAND = re.compile(r"^(?:\S*/)?(flowstruct|python3? -m solver)\s")


@dataclass
class Block:
    page: Path
    line: int
    language: str
    text: str
    mark: str = ""      # "", "skip" or "slow"
    reason: str = ""

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks_of(page: Path) -> list[Block]:
    """The fenced python/bash blocks of a page, with the marker above each, if any."""
    lines = page.read_text().splitlines()
    found, i = [], 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match or not match.group(1):
            i += 1
            continue
        start, language = i, match.group(1)
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            i += 1
        if language in ("python", "bash", "console", "shell"):
            block = Block(page, start + 1, language, "\n".join(lines[start + 1:i]))
            above = MARKER.search(lines[start - 1]) if start else None
            if above:
                block.mark, block.reason = above.group(1), above.group(2)
            elif page.name == "README.md":
                block.mark, block.reason = _readme_skip(block.text)
            found.append(block)
        i += 1
    return found


def _readme_skip(text: str) -> tuple[str, str]:
    for needle, reason in README_SKIPS.items():
        if needle in text:
            return "skip", reason
    return "", ""


def commands_of(text: str) -> list[list[str]]:
    """The flowstruct / python -m solver commands of a shell block, as argv lists."""
    joined = re.sub(r"\\\n\s*", " ", text)
    argvs = []
    for line in joined.splitlines():
        line = line.strip()
        if not COMMAND.match(line):
            continue
        words = shlex.split(line, comments=True)
        words = words[3:] if words[0].startswith("python") else words[1:]
        argvs.append(words)
    return argvs


def _expand(words: list[str]) -> list[str]:
    """Shell globs expanded as the shell would (a pattern matching nothing stays)."""
    out = []
    for w in words:
        out += sorted(glob.glob(w)) if any(c in w for c in "*?[") and glob.glob(w) else [w]
    return out


def tiny_argv(argv: list[str]) -> list[str]:
    """A run or sweep of a bundled scene, made tiny: the page's own ``--set`` values, with
    the spacing raised and the times lowered to TINY's (a later ``--set`` wins)."""
    if len(argv) < 2 or argv[0] not in ("run", "sweep") or argv[1] not in TINY:
        return argv
    given = {}
    for flag, value in itertools.pairwise(argv):
        if flag == "--set" and "=" in value:
            key, _, raw = value.partition("=")
            given[key] = raw
    tiny = _tiny_overrides(argv[1], {k: float(v) for k, v in given.items() if k in TINY[argv[1]]})
    for key, value in tiny.items():
        argv = [*argv, "--set", f"{key}={value:g}"]
    return argv


def _tiny_overrides(name, overrides):
    tiny = TINY.get(str(name))
    if not tiny:
        return overrides
    merged = dict(overrides or {})
    merged["spacing"] = max(float(merged.get("spacing", 0.0)), tiny["spacing"])
    for key in ("end_time", "output_interval"):
        merged[key] = min(float(merged.get(key, tiny[key])), tiny[key])
    return merged


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """The main job's history, ``out/dam_break_3d.nc``, at the tiny size: the README and the
    guide analyse it as the reader's first run left it."""
    import solver

    out = tmp_path_factory.mktemp("main_job") / "dam_break_3d.nc"
    scene = solver.load_scene("dam_break_3d", overrides=TINY["dam_break_3d"])
    assert solver.run(scene, out=out, progress=False).status == "completed"
    return out


@pytest.fixture
def tiny_scenes(monkeypatch):
    """solver.load_scene with every bundled scene made tiny (TINY)."""
    import solver.scene

    original = solver.scene.load_scene

    def load_scene(name, overrides=None, **keywords):
        merged = _tiny_overrides(name, {**(overrides or {}), **keywords})
        return original(name, overrides=merged)

    monkeypatch.setattr(solver.scene, "load_scene", load_scene)


def run_block(block: Block, namespace: dict) -> None:
    from flowstruct.cli import main

    if block.language == "python":
        code = compile(block.text, block.where, "exec")
        exec(code, namespace)  # noqa: S102 (the documentation's own example)
        return
    for argv in commands_of(block.text):
        argv = tiny_argv(_expand(argv))   # globs now: an earlier line may write the files
        if "--no-progress" not in argv and argv and argv[0] == "run":
            argv.append("--no-progress")
        code = main(argv)
        assert code == 0, f"{block.where}: {' '.join(argv)} exited {code}"


def _page_params():
    params = []
    for page in PAGES:
        if page.exists():
            params.append(pytest.param(page, False, id=page.name))
            if any(b.mark == "slow" for b in blocks_of(page)):
                params.append(pytest.param(page, True, id=f"{page.name}-slow",
                                           marks=pytest.mark.slow))
    return params


@pytest.mark.parametrize("page, with_slow", _page_params())
def test_page_examples_run(page, with_slow, tmp_path, monkeypatch, main_job, tiny_scenes):
    """Run the page's blocks in order in a folder holding only the main job's history
    (``out/dam_break_3d.nc``); a failing block names its line."""
    (tmp_path / "out").mkdir()
    shutil.copy(main_job, tmp_path / "out" / "dam_break_3d.nc")
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    ran = 0
    for block in blocks_of(page):
        if block.mark == "skip" or (block.mark == "slow" and not with_slow):
            assert block.mark == "slow" or block.reason, f"{block.where}: skip without a reason"
            continue
        try:
            run_block(block, namespace)
        except Exception as error:
            raise AssertionError(f"{block.where}: {type(error).__name__}: {error}") from error
        ran += 1
    import matplotlib.pyplot as plt

    plt.close("all")
    if not ran:
        pytest.skip(f"{page.name}: every block is marked to skip (with its reason)")


def test_markers_are_read():
    """The extractor itself: a marked block is skipped with its reason, a command found."""
    page = ROOT / "docs" / "getting_started.md"
    blocks = blocks_of(page)
    skipped = [b for b in blocks if b.mark == "skip"]
    assert skipped and all(b.reason for b in skipped)
    runnable = [b for b in blocks if not b.mark and b.language == "bash"]
    argvs = [a for b in runnable for a in commands_of(b.text)]
    assert ["run", "dam_break_3d"] == argvs[0][:2]
    def effective(argv):
        return dict(v.split("=") for f, v in itertools.pairwise(argv) if f == "--set")

    assert effective(tiny_argv(["run", "dam_break_3d", "--set", "spacing=0.05"])) == {
        "spacing": "0.15", "end_time": "0.1", "output_interval": "0.05"}
    # A page's shorter time and coarser spacing stand.
    short = tiny_argv(["run", "dam_break_2d", "--set", "end_time=0.05", "--set", "spacing=0.2"])
    assert effective(short) == {"spacing": "0.2", "end_time": "0.05", "output_interval": "0.05"}


def test_every_public_name_is_in_the_api_reference():
    """docs/api/*.md lists every name of flowstruct.__all__ and solver.__all__."""
    import flowstruct
    import solver

    text = (ROOT / "docs" / "api" / "flowstruct.md").read_text()
    listed = set(re.findall(r"^   (\w+)$", text, re.MULTILINE))
    assert set(flowstruct.__all__) <= listed, set(flowstruct.__all__) - listed
    text = (ROOT / "docs" / "api" / "solver.md").read_text()
    listed = set(re.findall(r"^   (\w+)$", text, re.MULTILINE))
    assert set(solver.__all__) - {"__version__"} <= listed
