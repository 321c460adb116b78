"""Move a fingertip to a target point (the approach phase)."""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_vector
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows

_XYZ = [0, 1, 2]


class FingertipPositionTask(Task):
    """``J_p q~dot = K (p_target - p_tip)`` on the kept rows (world frame).

    Args:
        tip: Fingertip frame name.
        target: Target position (3,) (m), world frame; change it with :meth:`set_target`.
        gain: ``K`` (1/s).
        rows: Kept coordinates, each 0, 1 or 2 (``(0, 1)`` in the plane).
        name: Name in the stack (default ``fingertip_<tip>``).
    """

    def __init__(
        self,
        tip: str,
        target: ArrayLike,
        gain: float = 10.0,
        rows: Sequence[int] = (0, 1, 2),
        name: str | None = None,
    ):
        super().__init__(name or f"fingertip_{tip}", gain)
        self.tip = tip
        try:
            kept = [operator.index(r) for r in rows]
        except TypeError:
            kept = [-1]
        if not all(0 <= r <= 2 for r in kept):
            raise InvalidInput(f"{self.name}.rows: coordinates 0, 1, 2 (x, y, z), got {rows!r}")
        self.rows = kept
        self.target = as_vector("target", target, 3)

    def set_target(self, target: ArrayLike) -> None:
        """Set a new target position (3,) (m)."""
        self.target = as_vector("target", target, 3)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``p_target - p_tip`` (kept rows)."""
        grasp.robot.update(state.q)
        return (self.target - grasp.robot.frame_position(self.tip))[self.rows]

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Positional frame Jacobian of the tip over ``q~`` (kept rows)."""
        grasp.robot.update(state.q)
        J = np.zeros((len(self.rows), grasp.n))
        J[:, : grasp.robot.nv] = grasp.robot.frame_jacobian(self.tip)[self.rows]
        return J

    @classmethod
    def _has_base_formulas(cls) -> bool:
        """Whether the class computes this class's rows (a subclass may change a formula)."""
        return cls._keeps(FingertipPositionTask, "compute_error", "compute_jacobian", "feedforward")

    @classmethod
    def batch_rows(cls, tasks: Sequence[Task], grasp: Grasp, state: SystemState) -> TaskRows | None:
        """The rows of :meth:`compute_rows` of every task, stacked, in one pass over the tips.

        Each task's rows are the same floats as its own call gives (``gain * (target - p)``
        and the Jacobian's kept rows). None where the class changed a formula or its rows.
        """
        kept = cls._keeps(FingertipPositionTask, "compute_rows") and cls._has_base_formulas()
        if not tasks or not kept:
            return None
        robot = grasp.robot
        robot.update(state.q)
        tips = cast("list[FingertipPositionTask]", list(tasks))
        frames = [robot._frame(robot.frame_id(t.tip)) for t in tips]
        gains = np.array([[t.gain] for t in tips])
        scaled = gains * (np.array([t.target for t in tips]) - np.array([f[1] for f in frames]))
        rows = tips[0].rows
        if all(t.rows == rows for t in tips):  # one selection for every tip (the usual case)
            values = (scaled if rows == _XYZ else scaled[:, rows]).reshape(-1)
            selection = _as_slice(rows)
            J_rows = np.concatenate([f[2][selection] for f in frames])
        else:
            values = np.concatenate([scaled[i, t.rows] for i, t in enumerate(tips)])
            J_rows = np.concatenate([f[2][t.rows] for f, t in zip(frames, tips)])
        nv = robot.nv
        if grasp.n == nv:
            return TaskRows(J_rows, values, values)
        A = np.zeros((J_rows.shape[0], grasp.n))
        A[:, :nv] = J_rows
        return TaskRows(A, values, values)

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``J q~dot = K (p_target - p_tip)``, kept rows (the base rows, on floats)."""
        if not type(self)._has_base_formulas():
            return super().compute_rows(grasp, state)  # a subclass changed the formulas
        robot = grasp.robot
        robot.update(state.q)
        _, p, J_tip = robot._frame(robot.frame_id(self.tip))
        rows = self.rows
        if rows == _XYZ:  # every row: whole-array operations (the same floats)
            values = self.gain * (self.target - p)
            J_rows = J_tip[:3]
        else:
            position = p.tolist()
            target = self.target.tolist()
            gain = self.gain
            # the float operations of gain * (target - position)[rows]
            values = np.array([gain * (target[r] - position[r]) for r in rows], dtype=float)
            J_rows = J_tip[_as_slice(rows)]
        n, nv = grasp.n, robot.nv
        J = J_rows.copy() if n == nv else np.zeros((len(rows), n))
        if n != nv:
            J[:, :nv] = J_rows
        return TaskRows(J, values, values)


def _as_slice(rows: list[int]) -> slice | list[int]:
    """``rows`` as a slice when they are consecutive (indexing then gives a view)."""
    first = rows[0] if rows else 0
    if rows == list(range(first, first + len(rows))):
        return slice(first, first + len(rows))
    return rows
