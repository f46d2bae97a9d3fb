"""Scene TOML I/O: the bundled scenes (``solver/scenes/*.toml``, read through
importlib.resources), scene files, :func:`load_scene` and :func:`scene_from_toml`."""

from __future__ import annotations

import difflib
import os
import stat
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from ..core import limits
from .build import build_scene
from .errors import Context
from .model import Scene, SceneError
from .overrides import apply_overrides, flatten
from .toml_format import dump_toml, tomllib


def _scenes_dir():
    return resources.files("solver").joinpath("scenes")


def list_scenes() -> list[tuple[str, str]]:
    """The bundled scenes as ``(name, description)``, sorted by name."""
    out = []
    for entry in _scenes_dir().iterdir():
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out.append((entry.name[: -len(".toml")], str(data.get("description", ""))))
    return sorted(out)


def _read_source(name_or_path: str | Path) -> tuple[str, str, str, str]:
    """(text, scene name, source, where) of a bundled scene name or a path to a file."""
    text_form = str(name_or_path)
    is_path = (
        isinstance(name_or_path, Path)
        or text_form.endswith(".toml")
        or "/" in text_form
        or "\\" in text_form
        or Path(text_form).exists()
    )
    if is_path:
        path = Path(text_form)
        return _read_file(path), path.stem, str(path), str(path)
    entry = _scenes_dir().joinpath(f"{text_form}.toml")
    if not entry.is_file():
        names = [n for n, _ in list_scenes()]
        close = difflib.get_close_matches(text_form, names, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise SceneError(
            f"unknown scene {text_form!r}: {hint}expected a bundled scene "
            f"({', '.join(names)}) or a path to a .toml file"
        )
    return entry.read_text(encoding="utf-8"), text_form, f"bundled:{text_form}", entry.name


def _read_file(path: Path) -> str:
    """A scene file's text, or a SceneError naming the file (unreadable, a folder, not
    UTF-8, not a regular file, over ``solver.core.limits.MAX_SCENE_BYTES``)."""
    try:
        return _read_bounded(path).decode("utf-8")
    except UnicodeDecodeError as err:
        bad = err.object[err.start:err.start + 1].hex()
        raise SceneError(f"{path}: not UTF-8 text (byte 0x{bad} at offset {err.start}): "
                         "expected a TOML file in UTF-8") from None
    except OSError as err:
        raise SceneError(f"cannot read scene file {path}: {err.strerror or err}") from None


def _read_bounded(path: Path) -> bytes:
    """The bytes of a regular file of at most MAX_SCENE_BYTES, refused otherwise before
    anything is read. Opened non-blocking and checked on the open descriptor (fstat), so
    a FIFO neither blocks the open nor is read, and a path swapped after a check cannot
    slip through; ``/dev/zero`` is a character device, refused unread."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(f.fileno())
        if not stat.S_ISREG(info.st_mode):
            limits.regular_file(path, "scene", error=SceneError)  # names what it is
            raise SceneError(f"{path}: not a regular file: expected a scene (.toml) file")
        if info.st_size > limits.MAX_SCENE_BYTES:
            raise SceneError(f"{path}: {info.st_size} bytes, over the "
                             f"{limits.MAX_SCENE_BYTES}-byte bound of a scene file "
                             "(solver.core.limits.MAX_SCENE_BYTES)")
        data = f.read(limits.MAX_SCENE_BYTES + 1)  # a file that grew since fstat: bounded
    if len(data) > limits.MAX_SCENE_BYTES:
        raise SceneError(f"{path}: over the {limits.MAX_SCENE_BYTES}-byte bound of a scene "
                         "file (solver.core.limits.MAX_SCENE_BYTES)")
    return data


def scene_from_toml(
    text: str,
    *,
    name: str = "scene",
    source: str = "<string>",
    where: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Scene:
    """Build a validated scene from TOML text (e.g. the ``scene_toml`` kept in a history).

    Parameters
    ----------
    text : str
        The scene as TOML (its keys: the scene key reference, :mod:`solver.scene`).
    name, source : str
        Stored on the scene; ``where`` (default: ``source``) names it in error messages.
    overrides : mapping, optional
        Dotted keys -> values, as for :func:`load_scene`.
    """
    where = where or source
    try:
        return _scene_from_text(text, name, source, where, overrides)
    except RecursionError:
        # tomllib, the overrides and the checks recurse into nested tables and arrays.
        raise SceneError(f"{where}: tables or arrays nested too deeply (in the file or an "
                         "override): expected a scene's few levels") from None


def _scene_from_text(text, name, source, where, overrides) -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{where}: not valid TOML: {err}") from err
    pairs = flatten(overrides or {})
    origins = apply_overrides(data, pairs, Context(where))
    if pairs:
        applied = " ".join(origins.values())
        text = f"# {source} with overrides: {applied}\n" + dump_toml(data)
    return build_scene(
        data, name=name, source=source, toml_text=text, ctx=Context(where, origins)
    )


def load_scene(
    name_or_path: str | Path, overrides: Mapping[str, Any] | None = None, **kw_overrides: Any
) -> Scene:
    """Load, override and validate a scene.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled scene name (see :func:`list_scenes`), or a path to a ``.toml`` file
        (anything ending in ``.toml``, containing a path separator, or an existing file).
    overrides : mapping, optional
        Dotted keys -> values, applied in order on top of the file: ``{"spacing": 0.02,
        "fluid.c_s": 20, "numerics.alpha": 0.1, "gravity.g": [0, -9.81],
        "block.0.upper": [1, 2]}``. Values have TOML types (use :func:`parse_override` for
        ``"key=value"`` strings from a command line).
    **kw_overrides
        The same as keywords, with ``__`` for ``.``: ``spacing=0.05, fluid__c_s=20``.
        Applied after ``overrides``.

    Returns
    -------
    Scene
        Frozen and validated; ``toml_text`` is the file's text, or, with overrides, the
        effective TOML after them, and ``source`` is the path or ``"bundled:<name>"``.

    Raises
    ------
    SceneError
        For an unknown scene, invalid TOML, an unknown key (with a suggestion), a missing,
        mistyped or impossible value, naming the file, the dotted key, the value and what
        was expected.
    """
    text, name, source, where = _read_source(name_or_path)
    merged = dict(overrides or {})
    merged.update({k.replace("__", "."): v for k, v in kw_overrides.items()})
    return scene_from_toml(text, name=name, source=source, where=where, overrides=merged)
