"""solver.core.limits: every user-given count is bounded (one line naming the option, the
value and the bound) and inputs must be regular files, checked before they are opened."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from solver.core import limits


def test_the_table_names_each_bound_by_its_constant():
    for option, (bound, constant) in limits.LIMITS.items():
        assert getattr(limits, constant) == bound, option
        assert isinstance(bound, int) and bound > 0
    assert limits.MAX_SCENE_BYTES == 1_000_000 and limits.MAX_GRID_CELLS == 10**8
    # Far above the paper's values (one pass of eq. 28, ~100 x 100 Q-R bins).
    assert limits.MAX_ITERATIONS >= 200 and limits.MAX_BINS >= 100


@pytest.mark.parametrize("value", [0, 1, 1000])
def test_check_count_accepts_the_closed_range(value):
    assert limits.check_count("--bins", value, limits.MAX_BINS) == value


def test_check_count_accepts_integer_like_values_and_a_lower_bound():
    import numpy as np

    number = limits.check_count("bins", np.int64(7), 10, lower=2)
    assert number == 7 and type(number) is int
    assert limits.check_count("--frame", 2, 2, lower=2) == 2


@pytest.mark.parametrize("value, message", [
    (1001, "--bins 1001: expected an integer from 0 to 1000 (the bound of --bins, "
           "solver.core.limits)"),
    (-1, "--bins -1: expected an integer from 0 to 1000 (the bound"),
    (True, "--bins True: expected an integer from 0 to 1000"),
    (2.0, "--bins 2.0: expected an integer from 0 to 1000"),
    ("5", "--bins '5': expected an integer from 0 to 1000"),
    (None, "--bins None: expected an integer"),
])
def test_check_count_refuses_with_one_line(value, message):
    with pytest.raises(ValueError) as err:
        limits.check_count("--bins", value, limits.MAX_BINS)
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_check_count_below_the_lower_bound():
    with pytest.raises(ValueError, match=r"^--workers 0: expected an integer from 1 to 256"):
        limits.check_count("--workers", 0, limits.MAX_WORKERS, lower=1)


def test_bound_text():
    assert limits.bound_text("--iterations") == f"at most {limits.MAX_ITERATIONS}"
    with pytest.raises(KeyError):
        limits.bound_text("--no-such-option")


def test_regular_file_returns_its_stat(tmp_path):
    path = tmp_path / "in.nc"
    path.write_bytes(b"x" * 10)
    assert limits.regular_file(path).st_size == 10
    assert limits.regular_file(str(path), max_bytes=10).st_size == 10
    link = tmp_path / "link.nc"
    link.symlink_to(path)
    assert limits.regular_file(link).st_size == 10  # links are followed


def test_regular_file_refusals(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing.nc: no such history file"):
        limits.regular_file(tmp_path / "missing.nc", "history")
    with pytest.raises(ValueError, match=r": is a folder, not a regular file: expected a "
                                         r"history file$"):
        limits.regular_file(tmp_path, "history")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match=r"pipe: is a FIFO \(named pipe\), not a regular file"):
        limits.regular_file(fifo)  # returns at once: never opened
    with pytest.raises(ValueError, match=r"^/dev/zero: is a character device"):
        limits.regular_file("/dev/zero")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 11)
    with pytest.raises(ValueError, match=r"big: 11 bytes, over the 10-byte bound of a scene "
                                         r"file \(solver.core.limits\)"):
        limits.regular_file(big, "scene", max_bytes=10)


def test_regular_file_raises_the_given_error_for_a_socket(tmp_path):
    class Refused(Exception):
        pass

    path = tmp_path / "s"
    server = socket.socket(socket.AF_UNIX)
    try:
        server.bind(str(path))
        with pytest.raises(Refused, match=r": is a socket, not a regular file"):
            limits.regular_file(Path(path), error=Refused)
    finally:
        server.close()
