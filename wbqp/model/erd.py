"""The robots example-robot-data installs: URDF files found through its installed files.

example-robot-data 6.x ships URDFs and meshes only (no Python module), under the
``share/example-robot-data/robots/`` folder of its installation. This module finds them
through the distribution's file list (:func:`importlib.metadata.files`), never a hard-coded
path, so it works in any environment (venv, conda, user site) where the wheel is installed.

Names are URDF stems (``alex_psyonic_hands``, ``ur5_robot``, ``panda``). When two files share
a stem (``anymal.urdf`` of ``anymal_b_simple_description`` and of
``anymal_c_simple_description``), the first in sorted path order keeps the stem and each other
one is named ``<description folder>/<stem>`` (``anymal_c_simple_description/anymal``). A name
``X`` that is not a stem but ``X_robot`` is (``ur5`` -> ``ur5_robot``) resolves to it, as
example-robot-data's former Python loader named them.

The scan is done once per process (cached); it does not import Pinocchio.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from ..errors import UnknownRobot

__all__ = [
    "DISTRIBUTION",
    "installed_urdfs",
    "is_installed",
    "package_dirs",
    "urdf_path",
    "version",
]

DISTRIBUTION = "example-robot-data"
"""The distribution name of example-robot-data (as ``pip`` knows it)."""

_PACKAGE_FOLDER = "example-robot-data"  # the folder package:// URIs name, under share/
_ROBOTS_FOLDER = "robots"
_ALIAS_SUFFIX = "_robot"


@dataclass(frozen=True)
class _Installation:
    """What one scan of the installed distribution found."""

    urdfs: tuple[tuple[str, Path], ...]  # (name, absolute path), sorted by relative path
    share: Path | None  # the folder holding example-robot-data/ (resolves package:// URIs)


@functools.lru_cache(maxsize=1)
def _scan() -> _Installation | None:
    """Scan the installed distribution's files once; None if it is not installed."""
    try:
        distribution = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return None
    files = distribution.files
    if files is None:  # installed without a RECORD: its files cannot be listed
        return None
    relative: list[PurePosixPath] = []
    for entry in files:
        parts = PurePosixPath(str(entry)).parts
        if (
            parts
            and parts[-1].endswith(".urdf")
            and _PACKAGE_FOLDER in parts
            and _ROBOTS_FOLDER in parts[parts.index(_PACKAGE_FOLDER) :]
        ):
            relative.append(PurePosixPath(*parts))
    relative.sort(key=str)
    share: Path | None = None
    if relative:  # the folder holding the example-robot-data/ folder of the URDFs
        parts = relative[0].parts
        share = Path(
            str(distribution.locate_file(PurePosixPath(*parts[: parts.index(_PACKAGE_FOLDER)])))
        )
    named: list[tuple[str, Path]] = []
    taken: set[str] = set()
    for rel in relative:
        path = Path(str(distribution.locate_file(rel)))
        if not path.is_file():  # listed in RECORD but removed since
            continue
        name = rel.stem
        if name in taken:
            parts = rel.parts
            folder = parts[parts.index(_ROBOTS_FOLDER, parts.index(_PACKAGE_FOLDER)) + 1]
            name = f"{folder}/{rel.stem}"
        taken.add(name)
        named.append((name, path))
    return _Installation(tuple(named), share if share is not None and share.is_dir() else None)


def version() -> str | None:
    """The installed example-robot-data version, or None when it is not installed."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return None


def is_installed() -> bool:
    """Whether example-robot-data is installed (with a file list) in this environment."""
    return _scan() is not None


def installed_urdfs() -> dict[str, Path]:
    """Every URDF example-robot-data installs: ``{name: absolute path}``, sorted by path.

    Names are URDF stems, made unique as the module docstring says. Empty when
    example-robot-data is not installed. The dictionary is a fresh copy.
    """
    installation = _scan()
    return {} if installation is None else dict(installation.urdfs)


def package_dirs() -> list[Path]:
    """Folders that resolve ``package://example-robot-data/...`` mesh URIs.

    Pinocchio's ``package_dirs``: the ``share`` folder that holds ``example-robot-data/``;
    empty when it is not installed.
    """
    installation = _scan()
    return [] if installation is None or installation.share is None else [installation.share]


def urdf_path(name: str) -> Path:
    """The URDF file of an example-robot-data robot.

    Args:
        name: A name of :func:`installed_urdfs` (or ``X`` for ``X_robot``).

    Raises:
        UnknownRobot: if example-robot-data is not installed (the message says so) or has no
            such robot (the message lists its robots).
    """
    installation = _scan()
    if installation is None:
        error = UnknownRobot(name, ())
        error.args = (
            f"unknown robot {name!r}: {DISTRIBUTION} is not installed "
            f"(pip install {DISTRIBUTION}), so none of its robots can be loaded",
        )
        raise error
    urdfs = dict(installation.urdfs)
    for candidate in (name, f"{name}{_ALIAS_SUFFIX}"):
        if candidate in urdfs:
            return urdfs[candidate]
    raise UnknownRobot(name, urdfs)
