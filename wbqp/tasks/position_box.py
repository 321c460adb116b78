"""Keep a point (a frame origin, a relative position, the centre of mass) inside a box."""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import Task, TaskRows

_AXES = ("x", "y", "z")


@runtime_checkable
class PositionSource(Protocol):
    """What a box needs of a task: a position (3,) and its Jacobian (3, n) over ``q~``.

    :class:`~wbqp.tasks.FrameTask` (world axes), :class:`~wbqp.tasks.RelativeFrameTask`
    (root axes) and :class:`~wbqp.tasks.ComTask` (world axes) provide them.
    """

    name: str

    def position(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """The point (3,) (m)."""
        ...

    def position_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``dp/dq~`` (3, n)."""
        ...


class PositionBoxTask(Task):
    """``lower <= p <= upper`` for the position ``p`` of a source task, as velocity dampers.

    The one mechanism for the position-type tasks used as inequalities: ``source`` is a
    :class:`~wbqp.tasks.FrameTask` (``p`` is the frame origin, world axes), a
    :class:`~wbqp.tasks.RelativeFrameTask` (``p`` in the root's axes) or a
    :class:`~wbqp.tasks.ComTask` (the centre of mass, world axes); only its
    ``position``/``position_jacobian`` are read (its target, mask and gain are not).

    QP rows on each axis with a finite bound (the same damper as
    :class:`~wbqp.constraints.JointLimits`, horizon ``T_h = 1/K``):
    ``clip(K (lower - p), -v, v) <= J_p q~dot <= clip(K (upper - p), -v, v)``, i.e. the
    linearised next position ``p + J_p q~dot / K`` stays in the box; ``v`` is ``max_speed``
    (a finite bound only). Outside the box the rows push ``p`` back (at most at ``v``).
    With an Euler step ``dt``, ``K dt <= 1`` never overshoots a face (to first order); the
    joint-limit damper of gain ``g`` at period ``dt`` is ``K = g / dt``. Put the box task at
    a priority above the tasks it must bound.

    For the projection law the task is active while ``p`` is outside the box, with error
    ``e = clip(p, lower, upper) - p`` and its exact Jacobian (``edot = -J q~dot``): the rows of
    ``J_p`` on the axes outside the box, zero on the others.

    Args:
        source: The task whose position is bounded.
        lower: Lower corner (3,) (m); ``-inf`` leaves an axis unbounded below.
        upper: Upper corner (3,) (m); ``+inf`` leaves an axis unbounded above.
        gain: ``K`` (1/s), > 0.
        max_speed: ``v`` (m/s), > 0; ``inf`` (default) for no clipping.
        name: Name in the stack (default ``box_<source name>``).

    Raises:
        InvalidInput: on a source without a position, bounds that are not (3,), NaN,
            ``lower > upper``, no finite bound at all, or a non-positive gain or speed.
    """

    inequality = True

    def __init__(
        self,
        source: PositionSource,
        lower: ArrayLike,
        upper: ArrayLike,
        gain: float = 20.0,
        max_speed: float = math.inf,
        name: str | None = None,
    ):
        if not isinstance(source, PositionSource):
            raise InvalidInput(
                "source must be a task with position() and position_jacobian() "
                f"(FrameTask, RelativeFrameTask, ComTask), got {type(source).__name__}"
            )
        super().__init__(name or f"box_{source.name}", gain)
        self.gain = as_scalar(f"{self.name}.gain", gain, positive=True)
        self.source = source
        self.lower = _as_bound(f"{self.name}.lower", lower, -math.inf)
        self.upper = _as_bound(f"{self.name}.upper", upper, math.inf)
        bad = np.flatnonzero(self.lower > self.upper)
        if bad.size:
            a = int(bad[0])
            raise InvalidInput(
                f"{self.name}: lower > upper on axis {_AXES[a]}: {self.lower[a]} > {self.upper[a]}"
            )
        rows = np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))
        if rows.size == 0:
            raise InvalidInput(f"{self.name}: every bound is infinite, the box bounds nothing")
        self.rows = rows.astype(np.intp)
        speed = float(max_speed)
        if not speed > 0.0:  # also rejects NaN
            raise InvalidInput(f"{self.name}.max_speed must be > 0, got {max_speed!r}")
        self.max_speed = speed

    def _position(self, grasp: Grasp, state: SystemState) -> tuple[FloatArray, FloatArray]:
        """``(p, J_p)`` on the bounded axes."""
        p = np.asarray(self.source.position(grasp, state), dtype=float)
        J = np.asarray(self.source.position_jacobian(grasp, state), dtype=float)
        return p[self.rows], J[self.rows]

    def _bounds(self) -> tuple[FloatArray, FloatArray]:
        return self.lower[self.rows], self.upper[self.rows]

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``clip(K (lower - p), -v, v) <= J_p q~dot <= clip(K (upper - p), -v, v)``."""
        p, J = self._position(grasp, state)
        lower, upper = self._bounds()
        row_lower = self.gain * (lower - p)  # -inf where unbounded below (p is finite)
        row_upper = self.gain * (upper - p)
        if math.isfinite(self.max_speed):
            v = self.max_speed
            row_lower = np.where(np.isfinite(lower), np.clip(row_lower, -v, v), -np.inf)
            row_upper = np.where(np.isfinite(upper), np.clip(row_upper, -v, v), np.inf)
        return TaskRows(J, row_lower, row_upper)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``clip(p, lower, upper) - p`` on the bounded axes: zero inside the box."""
        p, _ = self._position(grasp, state)
        lower, upper = self._bounds()
        return np.clip(p, lower, upper) - p

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``J_p`` on the axes outside the box, zero on the others (``edot = -J q~dot``)."""
        p, J = self._position(grasp, state)
        lower, upper = self._bounds()
        outside = (p < lower) | (p > upper)
        return np.where(outside[:, None], J, 0.0)

    def is_active(self, grasp: Grasp, state: SystemState) -> bool:
        """Whether ``p`` is outside the box."""
        p, _ = self._position(grasp, state)
        lower, upper = self._bounds()
        return bool(np.any((p < lower) | (p > upper)))

    def __repr__(self) -> str:
        return (
            f"PositionBoxTask(source={self.source.name!r}, name={self.name!r}, "
            f"gain={self.gain}, lower={self.lower.tolist()}, upper={self.upper.tolist()})"
        )


def _as_bound(name: str, value: Any, infinite_ok: float) -> FloatArray:
    """A (3,) corner of the box: finite entries, or the one infinity that means unbounded."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be 3 numbers, got {value!r}") from exc
    if array.shape != (3,):
        raise InvalidInput(f"{name} must have shape (3,) (x, y, z), got {array.shape}")
    bad = np.flatnonzero(~(np.isfinite(array) | (array == infinite_ok)))
    if bad.size:
        a = int(bad[0])
        raise InvalidInput(
            f"{name} must be finite or {infinite_ok} (unbounded), got {array[a]} on axis {_AXES[a]}"
        )
    array.setflags(write=False)
    return array
