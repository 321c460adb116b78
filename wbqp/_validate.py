"""Input checks shared by the package: shapes, finiteness, ranges; messages naming the value.

Two layers: ``as_scalar``/``as_vector``/``as_matrix`` turn an argument into a checked float
array; :class:`Field` and :class:`Relation` declare, once, what a schema key or a public
argument may hold (kind, finite, range, unit, default) and how inputs relate, so that every
refusal names the input, the value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from dataclasses import field as dataclass_field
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
    except (TypeError, ValueError, OverflowError) as exc:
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
    except (TypeError, ValueError, OverflowError) as exc:  # Overflow: an int beyond float
        raise InvalidInput(f"{name} must be numeric, got {type(value).__name__}") from exc


def _check_finite(name: str, array: FloatArray) -> None:
    if math.isfinite(float(array.sum())):
        return  # every entry is finite (a NaN or infinite entry makes the sum non-finite)
    if not np.isfinite(array).all():  # (a sum of finite entries may overflow: the test itself)
        bad = np.argwhere(~np.isfinite(array))[0]
        index = int(bad[0]) if bad.size == 1 else tuple(int(i) for i in bad)
        raise InvalidInput(f"{name} has a non-finite entry at index {index}: {array[tuple(bad)]}")


def _shape_text(shape: tuple[int | None, int | None]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


# -- declarative checks: one Field per input value, Relations between values ----------------


class _Required:
    """Marker of a :class:`Field` without a default: the value must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""The default of a :class:`Field` that has none (the value must be given)."""

KINDS = ("number", "integer", "boolean", "string", "vector", "choice", "strings", "vectors")
"""What a :class:`Field` may hold: a finite int or float (not a bool); an int; a bool; a
string; a list of finite numbers; one of a fixed set of strings; a list of strings; a list
of vectors (lists of finite numbers, each of ``size`` entries)."""


@dataclass(frozen=True)
class Field:
    """The declaration of one input value: its kind, its range, its unit and its default.

    Declared once per schema key or public argument; :meth:`problem` says what is wrong
    with a value, :meth:`check` raises it. Bounds apply to a number, an integer, and to
    every entry of a vector.

    Args:
        kind: One of :data:`KINDS`.
        minimum: ``value >= minimum``.
        maximum: ``value <= maximum``.
        exclusive_minimum: ``value > exclusive_minimum``.
        exclusive_maximum: ``value < exclusive_maximum``.
        choices: The allowed strings of a ``"choice"``.
        size: The length of a ``"vector"``, and of each vector of a ``"vectors"`` (None: any
            length).
        unit: Unit shown after the bounds (``"s"``, ``"N"``, ...).
        default: The value taken when the key is left out (:data:`REQUIRED`: none).
        nonempty: A ``"string"`` must not be empty (or blank); a ``"strings"`` must hold at
            least one string, none of them blank.

    Example::

        DT = Field("number", minimum=1e-5, maximum=0.1, unit="s")
        DT.check("dt", 1e-300)   # InvalidInput: dt must be in [1e-05, 0.1] s, got 1e-300
    """

    kind: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None
    choices: tuple[str, ...] = ()
    size: int | None = None
    unit: str = ""
    default: Any = REQUIRED
    nonempty: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Field kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if (self.kind == "choice") != bool(self.choices):
            raise ValueError("a 'choice' Field needs its choices, and only a 'choice' Field")

    @property
    def required(self) -> bool:
        """Whether the value must be given (there is no default)."""
        return self.default is REQUIRED

    def bounds(self) -> str:
        """The range as text: ``"> 0"``, ``">= 1"``, ``"in [1e-05, 0.1]"`` ("" if none)."""
        low = (
            ("[", self.minimum)
            if self.minimum is not None
            else ("(", self.exclusive_minimum)
            if self.exclusive_minimum is not None
            else None
        )
        high = (
            ("]", self.maximum)
            if self.maximum is not None
            else (")", self.exclusive_maximum)
            if self.exclusive_maximum is not None
            else None
        )
        if low is not None and high is not None:
            return f"in {low[0]}{low[1]:g}, {high[1]:g}{high[0]}"
        if low is not None:
            return f"{'>=' if low[0] == '[' else '>'} {low[1]:g}"
        if high is not None:
            return f"{'<=' if high[0] == ']' else '<'} {high[1]:g}"
        return ""

    def allowed(self) -> str:
        """What the field accepts, as text (``"a number in [1e-05, 0.1] s"``)."""
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        bounds = self._bounds_with_unit()
        what = {
            "number": "a finite number",
            "integer": "an int",
            "boolean": "a bool",
            "string": "a non-empty string" if self.nonempty else "a string",
            "vector": "a list of "
            + (f"{self.size} " if self.size is not None else "")
            + "finite numbers",
            "strings": "a list of " + ("non-empty " if self.nonempty else "") + "strings",
            "vectors": "a list of lists of "
            + (f"{self.size} " if self.size is not None else "")
            + "finite numbers",
        }[self.kind]
        return f"{what} {bounds}" if bounds else what

    def problem(self, name: str, value: Any) -> str | None:
        """What is wrong with ``value`` for the input called ``name``, or None if nothing.

        The text names the input, the value and what is allowed, e.g.
        ``"scenario.dt must be in [1e-05, 0.1] s, got 1e-300"``.
        """
        kind = self.kind
        if kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                return f"{name} = {value!r} (allowed: {', '.join(self.choices)})"
            return None
        if kind == "boolean":
            return None if isinstance(value, bool) else f"{name} must be a bool, got {value!r}"
        if kind == "string":
            if not isinstance(value, str):
                return f"{name} must be a str, got {value!r}"
            if self.nonempty and not value.strip():
                return f"{name} must be a non-empty string, got {value!r}"
            return None
        if kind == "integer":
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                return f"{name} must be an int, got {value!r}"
            return self._range_problem(name, value)
        if kind == "number":
            if not _is_number(value) or not _is_finite(value):
                return f"{name} must be a finite number, got {value!r}"
            return self._range_problem(name, value)
        if kind == "strings":
            if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
                return f"{name} must be a list of strings, got {value!r}"
            if self.nonempty and (not value or not all(v.strip() for v in value)):
                return f"{name} must be a list of non-empty strings (at least one), got {value!r}"
            return None
        if kind == "vectors":
            if not isinstance(value, list | tuple):
                return f"{name} must be {self.allowed()}, got {value!r}"
            for i, entry in enumerate(value):
                problem = self._vector_problem(f"{name}[{i}]", entry)
                if problem is not None:
                    return problem
            return None
        return self._vector_problem(name, value)

    def _vector_problem(self, name: str, value: Any) -> str | None:
        """What is wrong with ``value`` as one vector of this field (None: nothing)."""
        if not isinstance(value, list | tuple | np.ndarray) or not all(
            _is_number(v) for v in value
        ):
            return f"{name} must be a list of numbers, got {value!r}"
        if self.size is not None and len(value) != self.size:
            return f"{name} must have {self.size} numbers, got {len(value)}"
        for i, v in enumerate(value):
            if not _is_finite(v):
                return f"{name} must be a list of finite numbers, got {value!r} (entry {i})"
            if self._outside(v):
                return f"{name} entries must be {self._bounds_with_unit()}, got {value!r}"
        return None

    def check(self, name: str, value: Any, error: type[Exception] = InvalidInput) -> Any:
        """Return ``value`` if it is allowed; else raise ``error`` with :meth:`problem`."""
        problem = self.problem(name, value)
        if problem is not None:
            raise error(problem)
        return value

    def _bounds_with_unit(self) -> str:
        bounds = self.bounds()
        return f"{bounds} {self.unit}" if bounds and self.unit else bounds

    def _outside(self, v: Any) -> bool:
        return bool(
            (self.minimum is not None and v < self.minimum)
            or (self.maximum is not None and v > self.maximum)
            or (self.exclusive_minimum is not None and v <= self.exclusive_minimum)
            or (self.exclusive_maximum is not None and v >= self.exclusive_maximum)
        )

    def _range_problem(self, name: str, value: Any) -> str | None:
        if self._outside(value):
            return f"{name} must be {self._bounds_with_unit()}, got {value!r}"
        return None


@dataclass(frozen=True)
class Relation:
    """A condition between several inputs, declared once beside their :class:`Field` s.

    Args:
        text: The condition as the user reads it
            (``"phases.reconfigure_end + phases.ramp_duration <= scenario.duration"``).
        keys: The inputs it reads, in the order ``holds`` takes them.
        holds: ``holds(*values) -> bool``: whether the condition is met.
        why: What breaks otherwise (appended to the message).
        detail: ``detail(*values) -> str``: where it fails, for conditions over arrays of
            tables (``"phases[3].stop_below = 2.0 >= 2.0 N, the start force of tip_1"``);
            it replaces the list of the values read (None: that list).
    """

    text: str
    keys: tuple[str, ...]
    holds: Callable[..., bool]
    why: str = ""
    detail: Callable[..., str] | None = None

    def problem(self, values: Mapping[str, Any]) -> str | None:
        """What is wrong (the condition, why, and the values it read), or None if it holds."""
        args = [values[key] for key in self.keys]
        if self.holds(*args):
            return None
        why = f" ({self.why})" if self.why else ""
        if self.detail is not None:
            return f"{self.text} must hold{why}: {self.detail(*args)}"
        got = ", ".join(f"{key} = {value!r}" for key, value in zip(self.keys, args))
        return f"{self.text} must hold{why}, got {got}"


@dataclass(frozen=True)
class Table:
    """The declaration of one table of a schema: its keys, and keys that depend on one of them.

    Every instance has the keys of ``fields``; with a ``tag`` (a ``"choice"`` key of
    ``fields``) it also has those of ``variants[value of the tag]``, and only those: an
    ``[object]`` of ``shape = "sphere"`` has a ``radius`` and no ``height``. ``relations``
    read the table's own keys (named without the table's name); one applies to an instance
    that has every key it reads.

    Args:
        fields: ``{key: Field}`` of every instance.
        tag: The key whose value selects the variant (None: no variants).
        variants: ``{tag value: {key: Field}}``, one entry per choice of the tag.
        relations: Conditions between the table's keys.
    """

    fields: Mapping[str, Field]
    tag: str | None = None
    variants: Mapping[str, Mapping[str, Field]] = dataclass_field(default_factory=dict)
    relations: tuple[Relation, ...] = ()

    def __post_init__(self) -> None:
        if self.tag is not None:
            tag = self.fields.get(self.tag)
            if tag is None or tag.kind != "choice" or set(tag.choices) != set(self.variants):
                raise ValueError("a Table's tag must be a 'choice' field, one variant per choice")

    def keys_of(self, given: Mapping[str, Any]) -> dict[str, Field]:
        """The keys an instance may have (its variant's included; the tag must be valid)."""
        keys = dict(self.fields)
        if self.tag is not None:
            keys.update(self.variants[given[self.tag]])
        return keys

    def every_key(self) -> dict[str, Field]:
        """Every key of every variant (the first declaration of a key shared by several)."""
        keys = dict(self.fields)
        for variant in self.variants.values():
            for key, field in variant.items():
                keys.setdefault(key, field)
        return keys

    def problem(self, name: str, given: Any) -> str | None:
        """What is wrong with the table ``given`` called ``name``, or None if nothing.

        In order: not a table; the tag missing or invalid; an unknown key (the message lists
        the known ones); a missing key without default; a value its field refuses; a failed
        relation (prefixed with ``name``).
        """
        if not isinstance(given, dict):
            what = name if "[" in name else f"[{name}]"  # an array's entry: phases[2]
            return f"{what} must be a table, got a {type(given).__name__}"
        variant = ""
        if self.tag is not None:
            dotted = f"{name}.{self.tag}"
            if self.tag not in given:
                return f"missing key {dotted}"
            problem = self.fields[self.tag].problem(dotted, given[self.tag])
            if problem is not None:
                return problem
            variant = f" for {self.tag} = {given[self.tag]!r}"
        keys = self.keys_of(given)
        for key in given:
            if key not in keys:
                return f"unknown key {name}.{key} (known: {', '.join(keys)}){variant}"
        for key, field in keys.items():
            if key not in given:
                if field.required:
                    return f"missing key {name}.{key}{variant}"
                continue
            problem = field.problem(f"{name}.{key}", given[key])
            if problem is not None:
                return problem
        filled = self.filled(given)
        for relation in self.relations:
            if set(relation.keys) <= set(filled):
                problem = relation.problem(filled)
                if problem is not None:
                    return f"{name}: {problem}"
        return None

    def filled(self, given: Mapping[str, Any]) -> dict[str, Any]:
        """The instance with its missing keys at their defaults (``given`` must be valid)."""
        return {
            key: given[key] if key in given else _copied(field.default)
            for key, field in self.keys_of(given).items()
        }


@dataclass(frozen=True)
class TableArray:
    """The declaration of an array of tables (``[[name]]`` in TOML), each a :class:`Table`.

    Args:
        table: What every entry is.
        min_items: The fewest entries allowed.
        max_items: The most entries allowed (None: no bound).
    """

    table: Table
    min_items: int = 0
    max_items: int | None = None

    def problem(self, name: str, given: Any) -> str | None:
        """What is wrong with the array ``given`` called ``name`` (entries ``name[i]``)."""
        if not isinstance(given, list):
            return f"[[{name}]] must be an array of tables, got a {type(given).__name__}"
        if len(given) < self.min_items or (
            self.max_items is not None and len(given) > self.max_items
        ):
            most = "" if self.max_items is None else f" and at most {self.max_items}"
            return f"[[{name}]] must have at least {self.min_items}{most} entries, got {len(given)}"
        for i, entry in enumerate(given):
            problem = self.table.problem(f"{name}[{i}]", entry)
            if problem is not None:
                return problem
        return None

    def filled(self, given: list[Mapping[str, Any]]) -> list[dict[str, Any]]:
        """Every entry with its missing keys at their defaults (``given`` must be valid)."""
        return [self.table.filled(entry) for entry in given]


def check_options(
    what: str, given: Iterable[str], known: Iterable[str], error: type[Exception] = InvalidInput
) -> None:
    """Refuse option names that are not known, listing the known ones.

    Args:
        what: Who takes the options (``"HierarchySolver(backend='proxqp')"``).
        given: The names passed.
        known: The names accepted.
        error: The exception type raised.

    Raises:
        InvalidInput: (or ``error``) naming every unknown option and listing the known ones.
    """
    known = sorted(set(known))
    unknown = [name for name in given if name not in known]
    if unknown:
        names = ", ".join(repr(name) for name in unknown)
        plural = "s" if len(unknown) > 1 else ""
        raise error(f"{what}: unknown option{plural} {names} (known: {', '.join(known)})")


def as_rotation(name: str, value: ArrayLike, tolerance: float = 1e-6) -> FloatArray:
    """Return ``value`` as a finite (3, 3) rotation matrix (``R^T R = I``, ``det R = +1``).

    Raises:
        InvalidInput: if it is not (3, 3), not finite, or not a rotation within ``tolerance``.
    """
    R = as_matrix(name, value, (3, 3))
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > tolerance or np.linalg.det(R) < 0.0:
        raise InvalidInput(
            f"{name} must be a rotation matrix (R^T R = I within {tolerance:g}, det R = +1), "
            f"got |R^T R - I|_max = {error:.3g}, det R = {np.linalg.det(R):.6g}"
        )
    return R


def _copied(default: Any) -> Any:
    """A default as an instance takes it: lists copied (no instance shares the declaration's)."""
    return list(default) if isinstance(default, list) else default


def _is_finite(value: Any) -> bool:
    """``math.isfinite``; False for an int beyond the float range (a TOML file may hold one)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool | np.bool_) and isinstance(value, int | float | np.number)
