"""Every long command's progress is readable in a log (issue 26, solver.core.progress): with
stderr a file (not a terminal) each progress reporter writes plain lines, no carriage
returns, a line every 10% of the work (or 30 s) and one at the end, so at most 11 per
reporter; ``--no-progress`` writes none. One test per command family, each on a tiny input
(a 2D dam break of 0.02 s, a synthetic 3D history of 6 frames)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter

import pytest
from _structure_flows import abc_history

#: A progress line of solver.core.progress.LogProgress: "DESC: 40% (8/20 frame), ..."
LINE = re.compile(r"^(?P<desc>.+?): +(?P<percent>\d+)% \(.*?\), \d+ s elapsed")
#: 10 lines at 10%, 20%, ..., 100%, one more where the last update is not at 100%.
MOST = 11
TINY_RUN = ["--set", "spacing=0.05", "--set", "end_time=0.02", "--set", "output_interval=0.01"]


def _flowstruct(tmp_path, *args):
    """Run ``flowstruct ARGS`` with stderr written to a file (not a TTY); its text."""
    err = tmp_path / "stderr.log"
    with open(err, "w") as stream:
        result = subprocess.run([sys.executable, "-m", "flowstruct.cli", *map(str, args)],
                                stdout=subprocess.DEVNULL, stderr=stream, timeout=600,
                                check=False)
    text = err.read_text()
    assert result.returncode == 0, text
    return text


def _progress_lines(text):
    """{desc: [percent, ...]} of the progress lines in ``text``, checked plain."""
    assert "\r" not in text, "a carriage return in a log"
    assert "\x1b[" not in text, "a terminal escape sequence in a log"
    found = {}
    for line in text.splitlines():
        match = LINE.match(line)
        if match:
            found.setdefault(match["desc"], []).append(int(match["percent"]))
    return found


def _assert_plain(text, *descs):
    found = _progress_lines(text)
    assert set(descs) <= set(found), (descs, text)
    for desc, percents in found.items():
        assert 1 <= len(percents) <= MOST, (desc, percents)
        assert percents == sorted(percents) and percents[-1] == 100, (desc, percents)


def _assert_silent(text):
    assert _progress_lines(text) == {}, text


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    return abc_history(tmp_path_factory.mktemp("progress") / "abc.nc", frames=6, m=8)


def _quiet(capsys, *args):
    """Run ``flowstruct ARGS --no-progress`` in this process (stderr is pytest's capture,
    not a terminal: progress would be plain lines there too); its stderr."""
    from flowstruct.cli import main

    assert main([*map(str, args), "--no-progress"]) == 0
    return capsys.readouterr().err


def test_run_progress_is_plain_in_a_log(tmp_path, capsys):
    args = ["run", "dam_break_2d", "--out", tmp_path / "h.nc", *TINY_RUN]
    text = _flowstruct(tmp_path, *args)
    _assert_plain(text, "dam_break_2d")
    # simulated time as the total, in the run's own format
    assert re.search(r"dam_break_2d: 100% \(0\.02/0\.02 s\(sim\)\)", text), text
    _assert_silent(_quiet(capsys, *args, "--overwrite"))


# command and its arguments, the reporters it shows
COMMANDS = {
    "pdf": (["pdf", "{h}", "--out", "{t}/pdf.nc", "--bins", "20", "--eps-A", "0"],
            ["Q-R PDFs"]),
    "convert": (["convert", "{h}", "--out", "{t}/c.nc"], ["convert"]),
    "structures": (["structures", "{h}", "--out", "{t}/s.nc", "--no-figure"],
                   ["structures"]),
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_analysis_progress_is_plain_in_a_log(history, tmp_path, capsys, name):
    template, descs = COMMANDS[name]
    args = [a.format(h=history, t=tmp_path) for a in template]
    text = _flowstruct(tmp_path, *args)
    _assert_plain(text, *descs)
    # one line per frame here (6 frames: each is over 10%), ending at 6/6
    assert f"{descs[0]}: 100% (6/6 frame)" in text, text
    _assert_silent(_quiet(capsys, *args, "--overwrite"))


SWEEP = ["sweep", "dam_break_3d", "--param", "numerics.alpha=0.1,0.3", "--eps-A", "0",
         "--bins", "20", "--no-figures", "--workers", "1", "--set", "spacing=0.1",
         "--set", "end_time=0.02", "--set", "output_interval=0.01"]


@pytest.mark.slow  # a dask.distributed cluster's start and stop: 15 s on 2 cores
def test_sweep_progress_is_plain_in_a_log(tmp_path):
    """The runs, then the reduction on the sweep's dask.distributed cluster, whose own text
    bar would write carriage returns to stdout: ours counts the cluster's tasks."""
    text = _flowstruct(tmp_path, *SWEEP, "--out-dir", tmp_path / "sw")
    _assert_plain(text, "sweep dam_break_3d", "Q-R PDFs")
    assert "sweep dam_break_3d: 100% (2/2 run)" in text, text
    assert Counter(LINE.match(line)["desc"] for line in text.splitlines()
                   if LINE.match(line))["sweep dam_break_3d"] == 2  # one per run
    assert re.search(r"Q-R PDFs: 100% \((\d+)/\1 task\)", text), text


@pytest.mark.slow
def test_sweep_without_progress_is_silent(tmp_path):
    text = _flowstruct(tmp_path, *SWEEP, "--out-dir", tmp_path / "sw", "--no-progress")
    _assert_silent(text)
