"""Output paths checked before anything is computed: the file or folder a run will write.

A run that takes minutes must not be lost at its end to a path that could never be
written. :func:`output_file` and :func:`output_dir` resolve the path that will actually be
written and check, without writing anything there, that it can be: the path is not of the
wrong kind (a folder where a file goes, or the reverse), and its nearest existing parent is
a folder in which a file can be created (probed with a temporary file, removed at once).
Missing parent folders are created when the output is written.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import InvalidInput


def output_file(name: str, path: str | Path, suffix: str) -> Path:
    """The file that writing ``path`` will create, checked to be writable.

    Args:
        name: The argument, for messages (``"--out"``, ``"path"``).
        path: The requested path.
        suffix: The file type's suffix (``".npz"``): appended when ``path`` does not end
            with it (as :func:`numpy.savez` does), so the returned path is the real name.

    Raises:
        InvalidInput: naming ``name`` and the path, if it is an existing folder or cannot
            be created (a parent is a file, or its folder is not writable).
    """
    target = Path(path)
    if str(path) == "" or target.name == "":
        raise InvalidInput(f"{name}: {str(path)!r} is not a file name")
    _check_name_length(name, target.with_name(target.name + suffix))
    if target.is_dir() or str(path).endswith(("/", os.sep)):
        raise InvalidInput(
            f"{name} {str(path)!r} is a folder; give a file name such as "
            f"{str(target / ('run' + suffix))!r}"
        )
    if not target.name.endswith(suffix):
        target = target.with_name(target.name + suffix)
        if target.is_dir():
            raise InvalidInput(f"{name} {str(target)!r} is a folder, not a {suffix} file")
    _check_creatable(name, target.parent)
    return target


NAME_MAX = 255
"""The longest file name (bytes) of the usual file systems (ext4, APFS, NTFS)."""


def _check_name_length(name: str, target: Path) -> None:
    """Refuse a file name longer than the file system allows (naming ``name``)."""
    for part in target.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise InvalidInput(
                f"{name}: the name {part[:40]!r}... has {len(os.fsencode(part))} bytes, "
                f"more than the {NAME_MAX} a file name may have"
            )


def output_dir(name: str, path: str | Path) -> Path:
    """The folder ``path``, checked to be (or to become) a writable folder.

    Raises:
        InvalidInput: naming ``name`` and the path, if it is an existing file, or if it
            cannot be created or written in.
    """
    target = Path(path)
    if str(path) == "":
        raise InvalidInput(f"{name}: '' is not a folder name")
    _check_name_length(name, target)
    if target.exists() and not target.is_dir():
        raise InvalidInput(f"{name} {str(path)!r} is a file, not a folder")
    _check_creatable(name, target)
    return target


def _check_creatable(name: str, folder: Path) -> None:
    """Check that ``folder`` exists as a writable folder, or can be created as one."""
    existing = folder if str(folder) else Path(".")
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise InvalidInput(
            f"{name}: cannot create {str(folder)!r}: {str(existing)!r} is a file, not a folder"
        )
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise InvalidInput(
            f"{name}: cannot write in {str(existing)!r} ({exc.strerror or exc})"
        ) from exc
