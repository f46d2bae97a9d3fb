"""Where a run's history goes: checked before any work, locked while written, put in place
when the run ends, never destroyed by accident.

A run writes its history to a temporary file beside ``out`` (same folder, so the final
rename is atomic): ``.NAME.partial-<pid>``. It is put in place when the run ends, however it
ends (completed, unstable, interrupted), so a partial history is still a valid file at
``out``. When ``out`` did not exist at the start, the temporary file is also linked to
``out`` as soon as its first frame is on disk, so that a run that is killed outright
(SIGKILL, power loss between frames) still leaves every frame written so far at ``out``,
as :class:`~solver.core.history.HistoryWriter` promises; an existing ``out`` is replaced
only at the end, and only with ``overwrite``. A run that ends before its first frame
leaves no file (and an existing ``out`` untouched).

While a run writes, a lock file ``.NAME.lock`` beside ``out``, created with ``O_EXCL``,
holds its process id: a second run on the same ``out`` is refused while the first is
alive. A lock whose process is gone (a killed run) is stale: the next run takes it over and
removes the dead run's temporary files.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path


class OutputBusyError(FileExistsError):
    """Another live run is writing the same history."""


def _lock_path(out: Path) -> Path:
    return out.with_name(f".{out.name}.lock")


def partial_path(out: Path, pid: int | None = None) -> Path:
    """The temporary file of the run ``pid`` (default: this process) for ``out``."""
    return out.with_name(f".{out.name}.partial-{os.getpid() if pid is None else pid}")


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def _lock_owner(lock: Path) -> int | None:
    """The pid in a lock file; None when it cannot be read (being written, or garbage)."""
    try:
        return int(lock.read_text().strip() or "0")
    except (OSError, ValueError):
        return None


def check_destination(out, *, overwrite: bool) -> Path:
    """Refuse, before any work, an ``out`` that is a folder, in a folder that cannot be
    written, already being written by a live run, or existing without ``overwrite``.

    Raises IsADirectoryError, FileNotFoundError, PermissionError, OutputBusyError or
    FileExistsError, each with a one-line message naming the path.
    """
    out = Path(out)
    if out.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"--out {out} is a folder: expected a file "
                                              "path such as run.nc")
    folder = out.parent
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"cannot write {out}: {folder} is not a folder")
    existing = _existing_ancestor(folder)
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"cannot write {out}: folder {existing} is not "
                                            "writable")
    _refuse_live_lock(out)
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise FileExistsError(errno.EEXIST, f"{out} exists: pass --overwrite "
                                            "(solver.run(..., overwrite=True)) to replace it")
    return out


def _existing_ancestor(folder: Path) -> Path:
    """The nearest folder that exists (a missing ``out`` folder is created by the run)."""
    folder = folder.absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def _refuse_live_lock(out: Path) -> None:
    lock = _lock_path(out)
    if not lock.exists():
        return
    pid = _lock_owner(lock)
    if pid is None or _pid_alive(pid):
        who = f"pid {pid}" if pid else "another run"
        raise OutputBusyError(errno.EEXIST, f"{out} is being written by another run ({who}; "
                                            f"lock {lock}): wait for it or choose another --out")


class Destination:
    """The lock, the temporary file and the final rename of one run's history (module
    docstring). Use as a context manager around the run; :meth:`publish` after each frame
    and :meth:`finish` with the writer closed."""

    def __init__(self, out, *, overwrite: bool = False):
        self.out = check_destination(out, overwrite=overwrite)
        self.lock = _lock_path(self.out)
        self.partial = partial_path(self.out)
        self.early = False  # publish at the first frame (out did not exist)
        self.finished = False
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
        pid = _lock_owner(self.lock)
        if pid is None or _pid_alive(pid):
            _refuse_live_lock(self.out)  # raises while its owner lives
            return
        self._remove_temporary(pid)  # the dead run's
        self.lock.unlink(missing_ok=True)

    def _release(self) -> None:
        if self._locked and _lock_owner(self.lock) == os.getpid():
            self.lock.unlink(missing_ok=True)
        self._locked = False

    # ---- the history file ---------------------------------------------------------------
    def publish(self, path) -> None:
        """Make ``out`` the file at ``path`` now (a hard link, replaced atomically), when
        ``out`` did not exist before the run; otherwise nothing until :meth:`finish`."""
        if not self.early or _same_file(path, self.out):
            return
        link = Path(f"{path}.link")
        try:
            link.unlink(missing_ok=True)
            os.link(path, link)
            os.replace(link, self.out)
        except OSError:  # no hard links here (some network file systems): at the end
            link.unlink(missing_ok=True)
            self.early = False

    def finish(self, path, frames: int) -> None:
        """Put the closed history at ``path`` in place (``frames`` >= 1), or remove it and
        leave ``out`` as it was (no frame: nothing worth keeping)."""
        self.finished = True
        path = Path(path)
        if not path.exists():
            return
        if frames < 1:
            if self.early and _same_file(path, self.out):
                self.out.unlink()
            path.unlink()
        elif _same_file(path, self.out):
            path.unlink()  # out already is this file (rename would do nothing)
        else:
            os.replace(path, self.out)


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
