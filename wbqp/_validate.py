"""Input checks shared by the package: shapes and finiteness, messages naming the value."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInput

FloatArray = NDArray[np.float64]


def as_vector(name: str, value: ArrayLike, size: int | None = None) -> FloatArray:
    """Return ``value`` as a finite 1-D float array, checking its size.

    Args:
        name: Name of the argument, used in the error message.
        value: Anything numpy can turn into a 1-D array.
        size: Expected length, or None to accept any length.

    Raises:
        InvalidInput: if the value is not 1-D, has the wrong length, or a non-finite entry.
    """
    array = _as_float(name, value)
    if array.ndim != 1:
        raise InvalidInput(f"{name} must be a 1-D vector, got shape {array.shape}")
    if size is not None and array.shape[0] != size:
        raise InvalidInput(f"{name} must have length {size}, got {array.shape[0]}")
    _check_finite(name, array)
    return array


def as_matrix(name: str, value: ArrayLike, shape: tuple[int | None, int | None]) -> FloatArray:
    """Return ``value`` as a finite 2-D float array of the given shape (None: any size)."""
    array = _as_float(name, value)
    if array.ndim != 2:
        raise InvalidInput(f"{name} must be a 2-D matrix, got shape {array.shape}")
    for axis, expected in enumerate(shape):
        if expected is not None and array.shape[axis] != expected:
            raise InvalidInput(f"{name} must have shape {_shape_text(shape)}, got {array.shape}")
    _check_finite(name, array)
    return array


def as_scalar(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    """Return ``value`` as a finite float, optionally checking its sign."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(number):
        raise InvalidInput(f"{name} must be finite, got {number}")
    if positive and number <= 0.0:
        raise InvalidInput(f"{name} must be > 0, got {number}")
    if nonnegative and number < 0.0:
        raise InvalidInput(f"{name} must be >= 0, got {number}")
    return number


def _as_float(name: str, value: ArrayLike) -> FloatArray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric, got {type(value).__name__}") from exc


def _check_finite(name: str, array: FloatArray) -> None:
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        index = int(bad[0]) if bad.size == 1 else tuple(int(i) for i in bad)
        raise InvalidInput(f"{name} has a non-finite entry at index {index}: {array[tuple(bad)]}")


def _shape_text(shape: tuple[int | None, int | None]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
