"""Reading the TOML files wbqp takes (scenarios, robot profiles): by bundled name or path.

Parsed with :mod:`tomllib` (no code is evaluated); what is not a readable UTF-8 TOML file
is refused with the caller's error type, naming the file and the reason.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from .errors import WbqpError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def load_named_toml(
    name_or_path: str | Path,
    bundled: Mapping[str, Path],
    unknown: Callable[[str | Path, Iterable[str]], WbqpError],
    invalid: Callable[[str], WbqpError],
) -> tuple[Path, dict[str, Any]]:
    """The path and parsed content of a bundled file (by name) or of a file (by path).

    Args:
        name_or_path: A name in ``bundled``, or a path to an existing file.
        bundled: The bundled files by name.
        unknown: Builds the error for a name that is neither (given it and the names).
        invalid: Builds the error for a file that is not UTF-8 TOML (given the message).

    Raises:
        WbqpError: ``unknown(...)`` or ``invalid(...)``.
    """
    if str(name_or_path) in bundled:
        path = bundled[str(name_or_path)]
    elif _is_file(Path(name_or_path)):
        path = Path(name_or_path)
    else:
        raise unknown(name_or_path, bundled)
    try:
        with path.open("rb") as handle:
            return path, tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise invalid(f"{path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise invalid(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except ValueError as exc:  # tomllib's int(): more than sys.get_int_max_str_digits() digits
        raise invalid(f"{path}: not valid TOML: {exc}") from exc
    except RecursionError as exc:  # tomllib parses nested arrays and tables recursively
        raise invalid(f"{path}: not valid TOML: arrays or tables nested too deeply") from exc
    except OSError as exc:
        raise invalid(f"{path}: cannot be read: {exc.strerror}") from exc


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False where the name cannot be a file (too long: ENAMETOOLONG)."""
    try:
        return path.is_file()
    except OSError:
        return False
