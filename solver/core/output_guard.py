"""One guard for every file a command writes: the solver's history (``--out``) and summary
(``--summary-json``), and every output of the analysis commands (netCDF files, figures,
VTK files, a sweep's histories).

Before any work, :func:`check_outputs` refuses an output that

- is a folder, or lies under a path that is not one, or in a folder that cannot be written
  (a missing folder is fine: it is created, by every command alike);
- is one of the command's inputs or another of its outputs: the same file under another
  name (a symlink, a hard link, ``a/../b``), compared with :func:`os.path.samefile`
  (device and inode) where both exist, by resolved path otherwise;
- is being written by a live run (its lock ``.NAME.lock``, :mod:`solver.output_file`);
- exists, unless ``overwrite``.

:func:`atomic_output` then writes an output through a temporary file in the same folder
(``.NAME.tmp-<pid>...``), renamed into place only when it is complete: an interrupted or
failed write leaves the old file whole and no partial one. A full disk, seen as ``ENOSPC``
or as netCDF's ``HDF error`` with the disk's free space gone (:func:`os.statvfs`), is
raised as :class:`DiskFullError`, naming the device and the file.

Everything here is the standard library: ``solver`` and ``flowstruct`` both use it
(``flowstruct.io.checks.refuse_overwrite`` and ``atomic_file`` delegate to it).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path

#: Below this many free bytes on an output's file system, a netCDF/HDF5 write error is
#: taken for a full disk (HDF5 reports ENOSPC only as "HDF error"; a history's chunk of
#: one frame by 4096 particles is at most a few hundred kB, far below this).
DISK_FULL_BYTES = 16 * 2**20

#: The phrase of netCDF-C's error for a failure inside HDF5 (a full disk among others).
HDF_ERROR = "HDF error"


class OutputError(OSError):
    """An output problem; ``str`` is the one-line message alone (it names the path)."""

    def __str__(self) -> str:
        return self.strerror or super().__str__()


class OutputRefused(OutputError):
    """An output refused before any work (the command's arguments are at fault)."""


class OutputExistsError(OutputRefused, FileExistsError):
    """The output exists and ``overwrite`` was not given."""


class OutputBusyError(OutputRefused, FileExistsError):
    """A live run is writing the file (its lock names the process)."""


class OutputAliasError(OutputRefused, ValueError):
    """The output is an input, or another output, of the same command."""


class OutputFolderError(OutputRefused, PermissionError):
    """The output's folder cannot be created or written."""


class OutputIsFolderError(OutputRefused, IsADirectoryError):
    """A file output names a folder."""


class OutputNotFolderError(OutputRefused, NotADirectoryError):
    """A folder output (or an output's folder) names a file."""


class DiskFullError(OutputError):
    """No space left on the device of an output while writing it."""


# -- locks (written by solver.output_file.Destination) --------------------------------------


def lock_path(path) -> Path:
    """The lock file of a history being written: ``.NAME.lock`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


def lock_owner(lock) -> int | None:
    """The pid in a lock file; None when it cannot be read (being written, or garbage)."""
    try:
        return int(Path(lock).read_text().strip() or "0")
    except (OSError, ValueError):
        return None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (another user's counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def busy_error(path, advice="wait for it to end") -> OutputBusyError | None:
    """The error for ``path`` while a live run holds its lock, else None (no lock, or a
    stale one: its process is gone). A lock that cannot be read yet counts as live."""
    lock = lock_path(path)
    if not lock.exists():
        return None
    pid = lock_owner(lock)
    if pid is not None and not pid_alive(pid):
        return None
    who = f"run {pid}" if pid else "another run"
    return OutputBusyError(errno.EBUSY, f"{path} is being written by {who} (lock {lock}): "
                                        f"{advice}")


# -- checks before any work ------------------------------------------------------------------


def same_file(a, b) -> bool:
    """``a`` and ``b`` are one file: the same device and inode where both exist (hard
    links, symlinks), else the same resolved path (a file still to be written)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _labelled(paths):
    """``[(label, Path)]`` from a mapping label -> path or an iterable of paths (label "");
    None values are left out."""
    items = paths.items() if hasattr(paths, "items") else (("", p) for p in paths)
    return [(str(label), Path(p)) for label, p in items if p is not None]


def _named(label, path) -> str:
    return f"{label} {path}" if label else str(path)


def check_folder(folder, label="") -> Path:
    """Refuse an output folder that is a file, or whose nearest existing ancestor cannot
    be written (a missing folder is created by the command)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputNotFolderError(errno.ENOTDIR, f"{_named(label, folder)} is a file: "
                                                "expected a folder")
    _check_writable(folder, _named(label, folder))
    return folder


def _check_writable(folder, named) -> None:
    """The nearest existing ancestor of ``folder`` is a folder where a file can be made:
    tried with a hidden folder made and removed at once (``os.access`` says yes to root
    even in /proc or on a read-only bind)."""
    existing = Path(folder).absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputNotFolderError(errno.ENOTDIR, f"cannot write {named}: {existing} is not "
                                                  "a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".write-probe-", dir=existing))
    except OSError as err:
        raise OutputFolderError(errno.EACCES, f"cannot write {named}: folder {existing} is "
                                              f"not writable ({err.strerror or err})") from err


def check_outputs(outputs, inputs=(), *, overwrite=False, may_exist=(),
                  hint="pass --overwrite (overwrite=True) to replace it"):
    """Refuse, before any work, outputs that cannot or must not be written (module
    docstring); returns them as Paths, in order.

    Parameters
    ----------
    outputs, inputs : mapping label -> path, or iterable of paths
        A label (``"--out"``) starts the output's messages; None values are skipped.
    overwrite : bool
        Allow outputs that exist (they are replaced when their new content is complete).
    may_exist : iterable of paths
        Outputs allowed to exist whatever ``overwrite`` says (a history that a resumed
        run extends).
    hint : str
        How to allow an existing output, in its message.

    Raises
    ------
    OutputAliasError, OutputIsFolderError, OutputNotFolderError, OutputFolderError,
    OutputBusyError, OutputExistsError
        Each an :class:`OutputRefused` (an OSError; the alias error also a ValueError)
        with one line naming the path.
    """
    outs, ins = _labelled(outputs), _labelled(inputs)
    for k, (label, out) in enumerate(outs):
        for _, given in ins:
            if same_file(out, given):
                raise OutputAliasError(errno.EEXIST, f"{_named(label, out)}: is the input "
                                       f"{given}; refusing to write over an input (choose "
                                       "another output path)")
        for other_label, other in outs[:k]:
            if same_file(out, other):
                raise OutputAliasError(errno.EEXIST, f"{_named(label, out)}: is also the "
                                       f"output {_named(other_label, other)}; refusing to "
                                       "write two outputs to one file (choose another path)")
    allowed, folders = [Path(p) for p in may_exist], set()
    for label, out in outs:
        _check_one(label, out, overwrite or any(same_file(out, p) for p in allowed), hint)
        if out.parent.absolute() not in folders:  # once per folder (a VTK series: many)
            _check_writable(out.parent, _named(label, out))
            folders.add(out.parent.absolute())
    return [out for _, out in outs]


def _check_one(label, out, overwrite, hint):
    if out.is_dir():
        raise OutputIsFolderError(errno.EISDIR, f"{_named(label, out)} is a folder: expected "
                                              "a file path")
    if out.parent.exists() and not out.parent.is_dir():
        raise OutputNotFolderError(errno.ENOTDIR, f"cannot write {_named(label, out)}: "
                                                  f"{out.parent} is not a folder")
    busy = busy_error(out, "wait for it to end or choose another path")
    if busy is not None:
        raise busy
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise OutputExistsError(errno.EEXIST, f"{_named(label, out)} exists: {hint}")


# -- writing -----------------------------------------------------------------------------------


def temporary_path(path) -> Path:
    """The temporary file of this process for ``path``, in its folder (so the final
    rename is atomic), hidden, and ending in ``path``'s suffix (writers that pick a
    format by suffix, such as matplotlib's, still do)."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def atomic_output(path, *, overwrite=True):
    """Write ``path`` through a temporary file: yields the temporary path; when the block
    ends without an error it is renamed to ``path``, else removed (``path`` as it was).

    The folder is created if missing. Without ``overwrite`` the rename does not replace a
    file that appeared meanwhile (a hard link, which fails if ``path`` exists:
    OutputExistsError). A full disk is raised as :class:`DiskFullError`.
    """
    path = Path(path)
    with raise_disk_full(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_path(path)
    try:
        with raise_disk_full(path):
            yield temporary
            _put_in_place(temporary, path, overwrite)
    finally:
        with contextlib.suppress(OSError):
            temporary.unlink()


def _put_in_place(temporary, path, overwrite):
    if not overwrite:
        try:
            os.link(temporary, path)
            return
        except FileExistsError:
            raise OutputExistsError(errno.EEXIST, f"{path} exists (it appeared while it was "
                                                  "written): pass --overwrite to replace it")
        except OSError:  # no hard links here (some network file systems): rename
            pass
    os.replace(temporary, path)


# -- a full disk -------------------------------------------------------------------------------


def free_bytes(path) -> int | None:
    """Free bytes on the file system of ``path`` (or of its nearest existing folder); for
    root the reserved blocks count too, as they do for its writes."""
    folder = Path(path).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    blocks = st.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else st.f_bavail
    return blocks * st.f_frsize


def device_of(path) -> str:
    """The device (file system source) and mount point that ``path`` is written to."""
    folder = Path(os.path.realpath(Path(path).absolute()))
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    while not os.path.ismount(folder) and folder != folder.parent:
        folder = folder.parent
    source = None
    with contextlib.suppress(OSError):
        with open("/proc/self/mounts", encoding="utf-8", errors="replace") as mounts:
            for line in mounts:
                fields = line.split()
                if len(fields) > 1 and fields[1].replace("\\040", " ") == str(folder):
                    source = fields[0]
    return f"{source} (mounted at {folder})" if source else str(folder)


def disk_full_error(err: BaseException, path) -> DiskFullError | None:
    """``err`` as a :class:`DiskFullError` when it is a full disk while writing ``path``:
    ``ENOSPC``/``EDQUOT``; or, with less than :data:`DISK_FULL_BYTES` free there,
    netCDF's ``HDF error`` or its "Permission denied" in a folder that is writable
    (netCDF-C's report of a file it could not create on a full disk); None otherwise."""
    if isinstance(err, DiskFullError):
        return err
    full = isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT)
    if not full and _maybe_full(err, path):
        free = free_bytes(path)
        full = free is not None and free < DISK_FULL_BYTES
    if not full:
        return None
    free = free_bytes(path)
    left = f" ({free:,} bytes free)" if free is not None else ""
    return DiskFullError(errno.ENOSPC, f"no space left on {device_of(path)} writing "
                                       f"{path}{left}")


def _maybe_full(err, path) -> bool:
    """The errors netCDF/HDF5 give for a full disk (not ENOSPC itself)."""
    if isinstance(err, (RuntimeError, OSError)) and HDF_ERROR in str(err):
        return True
    folder = Path(path).parent
    return (isinstance(err, PermissionError) and folder.is_dir()
            and os.access(folder, os.W_OK | os.X_OK))


@contextlib.contextmanager
def raise_disk_full(path):
    """Raise a full disk while writing ``path`` as :class:`DiskFullError` (from the
    original error); every other error passes unchanged."""
    try:
        yield
    except (OSError, RuntimeError) as err:
        full = disk_full_error(err, path)
        if full is None or full is err:
            raise
        raise full from err
