"""Keep a finger's manipulability above a threshold (eqs. 24-25)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validate import as_scalar
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows

_UNBOUNDED_ABOVE = np.full(1, np.inf)


class ManipulabilityTask(Task):
    """``w_i = sqrt(det(J_i J_i^T)) >= w_bar`` for finger ``tip`` (eq. 24).

    As a QP inequality: ``grad w . qdot >= K (w_bar - w)``, so ``w`` returns above ``w_bar``
    at rate ``K`` and may not fall below it. For the projection law the task is active while
    ``w < w_bar`` with error ``w_bar - w`` (the paper's ``sigma_w = (w_bar - w)^2 / 2`` of
    eq. 25 has the same zero set).

    Args:
        tip: Fingertip frame of the finger.
        threshold_m2: ``w_bar`` in m^2 for the 2-row planar Jacobian (m^3 for three rows).
        gain: ``K`` (1/s).
        rows: Rows of the positional Jacobian (``(0, 1)`` for the planar case).
        margin: Relative margin ``m``: the QP rows aim at ``w_bar (1 + m)``, so a finger that
            starts below ``w_bar`` crosses it in finite time (``ln((w_bar (1 + m) - w_0) /
            (w_bar m)) / K``) instead of approaching it only asymptotically.
        name: Name in the stack (default ``manipulability_<tip>``).
    """

    inequality = True

    def __init__(
        self,
        tip: str,
        threshold_m2: float,
        gain: float = 5.0,
        rows: Sequence[int] = (0, 1),
        margin: float = 0.0,
        name: str | None = None,
    ):
        super().__init__(name or f"manipulability_{tip}", gain)
        self.tip = tip
        self.threshold = as_scalar("threshold_m2", threshold_m2, nonnegative=True)
        self.rows = tuple(rows)
        self.margin = as_scalar("margin", margin, nonnegative=True)
        self._value_key = f"manipulability:{tip}:{self.rows}"  # cached per state and robot
        self._gradient_key = f"manipulability-gradient:{tip}:{self.rows}"
        self._batch_key = f"manipulability-batch:{self.rows}"

    def value(self, grasp: Grasp, state: SystemState) -> float:
        """``w_i`` at the state (m^2 for two rows)."""
        robot = grasp.robot

        def compute() -> float:
            robot.update(state.q)
            return robot.manipulability(self.tip, self.rows)

        return float(state.memo(self._value_key, robot, compute, object_free=True))

    def _gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``grad w`` over ``q`` (nv,), cached in the state with ``w``.

        When the tip is one of the robot's fingertips, ``w`` and ``grad w`` of every
        fingertip (same rows) come from one vectorised pass, cached for the other fingers'
        tasks; a singular finger still raises through the single-finger path.
        """
        robot = grasp.robot
        return state.memo(
            self._gradient_key,
            robot,
            lambda: self._compute_gradient(robot, state),
            object_free=True,
        )

    def _batch(
        self, robot: Robot, state: SystemState
    ) -> tuple[list[float], FloatArray, list[bool]]:
        """Every fingertip's ``w``, gradient and validity at ``state``, once per state."""
        tips = robot.fingertips
        return state.memo(
            self._batch_key,
            robot,
            lambda: robot._manipulability_batch(tips, self.rows),
            object_free=True,
        )

    def _compute_gradient(self, robot: Robot, state: SystemState) -> FloatArray:
        robot.update(state.q)
        tips = robot.fingertips
        if self.tip in tips:
            ws, gradients, valid = self._batch(robot, state)
            f = tips.index(self.tip)
            if valid[f]:
                state.memo(self._value_key, robot, lambda: ws[f], object_free=True)
                return gradients[f].copy()
        # not a fingertip, or singular: the path that raises
        w, gradient = robot._manipulability_and_gradient(self.tip, self.rows)
        state.memo(self._value_key, robot, lambda: w, object_free=True)
        return gradient

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``[w_bar - w]``: positive when the finger is below the threshold."""
        return np.array([self.threshold - self.value(grasp, state)])

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``grad w`` over ``q~`` (1, n); zero on the contact variables."""
        J = np.zeros((1, grasp.n))
        J[0, : grasp.robot.nv] = self._gradient(grasp, state)
        return J

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``grad w . q~dot >= K (w_bar (1 + m) - w)``."""
        robot = grasp.robot
        tips = robot.fingertips
        if self.tip in tips and type(self) is ManipulabilityTask:
            # the rows straight from the fingertips' batch (what the calls below read)
            robot.update(state.q)
            ws, gradients, valid = self._batch(robot, state)
            f = tips.index(self.tip)
            if valid[f]:
                w = float(state.memo(self._value_key, robot, lambda: ws[f], object_free=True))
                J = np.zeros((1, grasp.n))
                J[0, : robot.nv] = gradients[f]
                error = self.threshold - w
                lower = np.array([self.gain * (error + self.margin * self.threshold)])
                return TaskRows(J, lower, _UNBOUNDED_ABOVE.copy())
        J = self.compute_jacobian(grasp, state)  # first: it caches w as well
        # the float operations of gain * (compute_error + margin * threshold)
        error = self.threshold - self.value(grasp, state)
        lower = np.array([self.gain * (error + self.margin * self.threshold)])
        return TaskRows(J, lower, _UNBOUNDED_ABOVE.copy())

    def is_active(self, grasp: Grasp, state: SystemState) -> bool:
        """Whether ``w < w_bar``."""
        return bool(self.compute_error(grasp, state)[0] > 0.0)
