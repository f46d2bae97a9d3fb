"""Where a run's history goes: checked before any work, locked while written, put in place
when the run ends, never destroyed by accident.

A run writes its history to a temporary file beside ``out`` (same folder, so the final
rename is atomic): ``.NAME.partial-<pid>``. When ``out`` did not exist at the start, the
temporary file is also linked to ``out`` as soon as its first frame is on disk, so that a
run that is killed outright (SIGKILL, power loss between frames) still leaves every frame
written so far at ``out``, as :class:`~solver.core.history.HistoryWriter` promises; a run
that stops (unstable, interrupted) leaves its partial history there, a valid file.

An existing ``out`` is replaced only with ``overwrite``, and only by a run that completes:
the history of an interrupted or failed rerun is kept beside it as ``NAME.partial.nc``
(:func:`kept_path`) and ``out`` stays as it was. A resumed run extends ``out`` (its history
holds every old frame) and replaces it however it ends. A run that ends before its first
frame leaves no file (and an existing ``out`` untouched).

While a run writes, a lock file ``.NAME.lock`` beside ``out``, created with ``O_EXCL``,
holds its process id: a second run on the same ``out`` is refused while the first is
alive, and the analysis readers name that run when they cannot open the file
(:func:`solver.core.output_guard.busy_error`). A lock whose process is gone (a killed run)
is stale: the next run takes it over and removes the dead run's temporary files.

The checks before any work are those of every output
(:func:`solver.core.output_guard.check_outputs`).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from .core.output_guard import (
    OutputBusyError,
    busy_error,
    check_outputs,
    lock_owner,
    lock_path,
    pid_alive,
)

__all__ = ["Destination", "OutputBusyError", "check_destination", "kept_path", "partial_path"]

#: How to allow an existing ``--out``, in its message.
OVERWRITE_HINT = "pass --overwrite (solver.run(..., overwrite=True)) to replace it"


def partial_path(out: Path, pid: int | None = None) -> Path:
    """The temporary file of the run ``pid`` (default: this process) for ``out``."""
    return out.with_name(f".{out.name}.partial-{os.getpid() if pid is None else pid}")


def kept_path(out) -> Path:
    """Where the history of an interrupted or failed ``--overwrite`` rerun is kept,
    beside the ``out`` it did not replace: ``NAME.partial.nc`` for ``NAME.nc``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def check_destination(out, *, overwrite: bool, inputs=(), extends: bool = False) -> Path:
    """Refuse, before any work, an ``out`` that is a folder, in a folder that cannot be
    written, one of the run's ``inputs`` (the scene file), already being written by a live
    run, or existing without ``overwrite`` (or ``extends``: a resumed run's history).

    Raises IsADirectoryError, NotADirectoryError, PermissionError, OutputBusyError,
    FileExistsError or ValueError (the output is an input), each with a one-line message
    naming the path (:func:`solver.core.output_guard.check_outputs`).
    """
    out = Path(out)
    check_outputs({"--out": out}, inputs, overwrite=overwrite,
                  may_exist=[out] if extends else (), hint=OVERWRITE_HINT)
    return out


def _refuse_live_lock(out: Path) -> None:
    busy = busy_error(out, "wait for it or choose another --out")
    if busy is not None:
        raise busy


class Destination:
    """The lock, the temporary file and the final rename of one run's history (module
    docstring). Use as a context manager around the run; :meth:`publish` after each frame
    and :meth:`finish` with the writer closed."""

    def __init__(self, out, *, overwrite: bool = False, inputs=(), extends: bool = False):
        self.out = check_destination(out, overwrite=overwrite, inputs=inputs, extends=extends)
        self.lock = lock_path(self.out)
        self.partial = partial_path(self.out)
        self.extends = extends  # a resumed run: its history holds every old frame
        self.early = False  # publish at the first frame (out did not exist)
        self.finished = False
        self.kept = None  # where an unfinished rerun's history went (out left as it was)
        self._locked = False

    def __enter__(self):
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._acquire()
        self.early = not (self.out.exists() or self.out.is_symlink())
        return self

    def __exit__(self, *exc):
        try:
            if not self.finished:  # the run stopped before its history was started
                self._remove_temporary(os.getpid())
        finally:
            self._release()
        return False

    def _remove_temporary(self, pid: int) -> None:
        """The temporary files of run ``pid``: ``.NAME.partial-<pid>`` and its siblings."""
        for path in self.out.parent.glob(f".{self.out.name}.partial-{pid}*"):
            path.unlink(missing_ok=True)

    # ---- the lock -------------------------------------------------------------------------
    def _acquire(self) -> None:
        """Create the lock (O_EXCL); a stale one (dead pid) is taken over, once."""
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                self._take_over_stale()
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            self._locked = True
            return
        _refuse_live_lock(self.out)
        raise OutputBusyError(errno.EEXIST, f"{self.out}: cannot take the lock {self.lock}")

    def _take_over_stale(self) -> None:
        pid = lock_owner(self.lock)
        if pid is None or pid_alive(pid):
            _refuse_live_lock(self.out)  # raises while its owner lives
            return
        self._remove_temporary(pid)  # the dead run's
        self.lock.unlink(missing_ok=True)

    def _release(self) -> None:
        if self._locked and lock_owner(self.lock) == os.getpid():
            self.lock.unlink(missing_ok=True)
        self._locked = False

    # ---- the history file ---------------------------------------------------------------
    def publish(self, path) -> None:
        """Make ``out`` the file at ``path`` now (a hard link, replaced atomically), when
        ``out`` did not exist before the run; otherwise nothing until :meth:`finish`."""
        if not self.early or _same_inode(path, self.out):
            return
        link = Path(f"{path}.link")
        try:
            link.unlink(missing_ok=True)
            os.link(path, link)
            os.replace(link, self.out)
        except OSError:  # no hard links here (some network file systems): at the end
            link.unlink(missing_ok=True)
            self.early = False

    def finish(self, path, frames: int, complete: bool = True) -> None:
        """Put the closed history at ``path`` in place (``frames`` >= 1), or remove it and
        leave ``out`` as it was (no frame: nothing worth keeping).

        A run that did not complete (interrupted, unstable, failed) never replaces an
        ``out`` that existed before it (``--overwrite``): its history is kept beside it
        as :func:`kept_path` (replacing an earlier one there), recorded in :attr:`kept`.
        A resumed run's history (``extends``) holds every frame of the old one and
        replaces it however it ends.
        """
        self.finished = True
        path = Path(path)
        if not path.exists():
            return
        if frames < 1:
            if self.early and _same_inode(path, self.out):
                self.out.unlink()
            path.unlink()
        elif _same_inode(path, self.out):
            path.unlink()  # out already is this file (rename would do nothing)
        elif complete or self.early or self.extends or not self.out.exists():
            os.replace(path, self.out)
        else:
            self.kept = kept_path(self.out)
            os.replace(path, self.kept)


def _same_inode(a, b) -> bool:
    """Both exist and are one file (a hard link of the other)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
