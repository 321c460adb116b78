"""One priority level of a hierarchy: rows ``lower <= A x <= upper``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidLevel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Level:
    """Linear rows ``lower <= A x <= upper`` that share one priority.

    A row with ``lower[i] == upper[i]`` is an equality ``a_i x = b_i``; a row with one side
    infinite (``-inf`` or ``+inf``) is one-sided. As a task, a level asks for the least
    squared violation ``sum_i dist(a_i x, [lower_i, upper_i])^2``; as a hard constraint it
    must hold exactly.

    Args:
        A: Row matrix, shape ``(m, n)``, finite. ``m = 0`` gives an empty level.
        lower: Lower bounds, shape ``(m,)``; entries may be ``-inf`` (never NaN or ``+inf``).
        upper: Upper bounds, shape ``(m,)``; entries may be ``+inf`` (never NaN or ``-inf``).
        name: Optional label used in messages and reports.

    Raises:
        InvalidLevel: on a wrong shape, a non-finite entry of ``A``, a NaN bound, a bound
            infinite on the wrong side, or ``lower > upper``; the message names the row.
    """

    A: FloatArray
    lower: FloatArray
    upper: FloatArray
    name: str = ""
    is_equality: NDArray[np.bool_] = field(init=False, repr=False)
    equality_rows: NDArray[np.intp] = field(init=False, repr=False)
    inequality_rows: NDArray[np.intp] = field(init=False, repr=False)

    def __init__(self, A: ArrayLike, lower: ArrayLike, upper: ArrayLike, name: str = "") -> None:
        label = f"level {name!r}" if name else "level"
        try:
            A_arr = np.array(A, dtype=np.float64, ndmin=2, copy=True)
            lo = np.array(lower, dtype=np.float64, ndmin=1, copy=True)
            up = np.array(upper, dtype=np.float64, ndmin=1, copy=True)
        except (TypeError, ValueError, OverflowError) as exc:  # Overflow: an int beyond float
            raise InvalidLevel(f"{label}: A, lower and upper must be numeric ({exc})") from exc
        if A_arr.ndim != 2:
            raise InvalidLevel(f"{label}: A must be 2-D, got shape {A_arr.shape}")
        m = A_arr.shape[0]
        if lo.ndim != 1 or up.ndim != 1 or lo.shape[0] != m or up.shape[0] != m:
            raise InvalidLevel(
                f"{label}: A has {m} rows but lower has shape {lo.shape} and upper {up.shape}"
            )
        bad = ~np.isfinite(A_arr)
        if bad.any():
            row, col = (int(i) for i in np.argwhere(bad)[0])
            raise InvalidLevel(
                f"{label}: row {row}: A[{row}, {col}] = {A_arr[row, col]} is not finite"
            )
        problems = np.isnan(lo) | np.isnan(up) | (lo == np.inf) | (up == -np.inf) | (lo > up)
        if problems.any():
            i = int(np.argmax(problems))
            if np.isnan(lo[i]) or np.isnan(up[i]):
                why = f"bound is NaN (lower={lo[i]}, upper={up[i]})"
            elif lo[i] == np.inf:
                why = "lower bound is +inf"
            elif up[i] == -np.inf:
                why = "upper bound is -inf"
            else:
                why = f"lower {lo[i]} > upper {up[i]}"
            raise InvalidLevel(f"{label}: row {i}: {why}")
        for array in (A_arr, lo, up):
            array.setflags(write=False)
        eq = lo == up
        eq.setflags(write=False)
        object.__setattr__(self, "A", A_arr)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", up)
        object.__setattr__(self, "name", str(name))
        object.__setattr__(self, "is_equality", eq)
        object.__setattr__(self, "equality_rows", np.flatnonzero(eq))
        object.__setattr__(self, "inequality_rows", np.flatnonzero(~eq))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def _trusted(
        cls,
        A: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        name: str,
        is_equality: NDArray[np.bool_],
        equality_rows: NDArray[np.intp],
        inequality_rows: NDArray[np.intp],
        stack: tuple[tuple[FloatArray, FloatArray, FloatArray], int, int] | None = None,
    ) -> Level:
        """Internal: a level from arrays the caller has already validated and classified.

        For :class:`wbqp.control.TaskStack`, which checks its stacked rows once per tick
        (shapes, finite ``A``, bounds as :meth:`__init__` requires) and falls back to the
        validating constructor, and so to its :class:`InvalidLevel` message, when a check
        fails; it classifies the rows of all its levels at once (``is_equality`` is
        ``lower == upper``, ``equality_rows`` and ``inequality_rows`` the indices of its true
        and false entries). Nothing is copied or checked: ``A`` (m, n), ``lower`` and
        ``upper`` (m,) must be float64, and every array read-only (views of read-only
        arrays are). Not public API: every other caller should use ``Level(...)``.

        ``stack``: ``((A_s, lower_s, upper_s), start, end)`` when the level's arrays equal
        rows ``start:end`` of those arrays (C-contiguous, float64, which nothing may write
        to), where the solver may read them (:func:`~wbqp.hierarchy.cascade.stacked_rows`)
        instead of stacking the levels' rows again.
        """
        self = object.__new__(cls)
        # Frozen dataclass: the fields go straight into the instance dictionary.
        vars(self).update(
            A=A,
            lower=lower,
            upper=upper,
            name=name,
            is_equality=is_equality,
            equality_rows=equality_rows,
            inequality_rows=inequality_rows,
            _stack=stack,
        )
        return self

    @classmethod
    def equality(cls, A: ArrayLike, b: ArrayLike, name: str = "") -> Level:
        """Rows ``A x = b``."""
        b_arr = np.array(b, dtype=np.float64, ndmin=1)
        return cls(A, b_arr, b_arr, name=name)

    @classmethod
    def inequality(
        cls,
        A: ArrayLike,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        name: str = "",
    ) -> Level:
        """Rows ``lower <= A x <= upper``; a missing side is unbounded."""
        A_arr = np.array(A, dtype=np.float64, ndmin=2)
        m = A_arr.shape[0]
        lo = np.full(m, -np.inf) if lower is None else lower
        up = np.full(m, np.inf) if upper is None else upper
        return cls(A_arr, lo, up, name=name)

    @classmethod
    def box(cls, n: int, lower: ArrayLike, upper: ArrayLike, name: str = "box") -> Level:
        """Bounds ``lower <= x <= upper`` on all ``n`` variables (scalars broadcast)."""
        lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), (n,))
        up = np.broadcast_to(np.asarray(upper, dtype=np.float64), (n,))
        return cls(np.eye(n), lo, up, name=name)

    # ----------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        """Number of variables (columns of ``A``)."""
        return int(self.A.shape[1])

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.A.shape[0])

    def __len__(self) -> int:
        return self.m

    def __repr__(self) -> str:
        n_eq = int(self.is_equality.sum())
        label = f"{self.name!r}, " if self.name else ""
        return f"Level({label}{self.m} rows ({n_eq} equalities) x {self.n} variables)"

    # ----------------------------------------------------------------- evaluation
    def violation(self, x: ArrayLike) -> FloatArray:
        """Per-row violation ``max(lower - a_i x, a_i x - upper, 0)`` (distance to the bounds)."""
        ax = self.A @ np.asarray(x, dtype=np.float64)
        return np.maximum(np.maximum(self.lower - ax, ax - self.upper), 0.0)

    def violation_norm(self, x: ArrayLike) -> float:
        """Euclidean norm of :meth:`violation`; the level's cost is its square."""
        if not self.m:
            return 0.0
        v = self.violation(x)
        return math.sqrt(float(v @ v))
