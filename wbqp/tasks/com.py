"""Centre of mass of the whole robot to a target point."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_vector
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ._pose import as_mask, pad_columns
from .base import Task

_COM_ROW_NAMES = ("x", "y", "z")
_COM_KEY = "com_task:com_and_jacobian"


class ComTask(Task):
    """``J_c q~dot = K (c_t - c)`` for the robot's centre of mass ``c`` (world frame).

    ``c`` and ``J_c = dc/dq`` come from ``pinocchio.centerOfMass`` /
    ``pinocchio.jacobianCenterOfMass`` on the full model (at the robot's model configuration
    when it has couplings or locked joints), ``J_c`` mapped to the controller's columns by the
    chain rule. Exact: ``edot = -J_c q~dot``; met, each kept row decays as ``exp(-K t)``.
    The contact-variable columns are zero. Both are computed once per state (shared by every
    :class:`ComTask` of a stack) on a Pinocchio ``data`` of the task's own, so the robot's
    cached kinematics stay untouched.

    A centre of mass kept inside a box is a :class:`~wbqp.tasks.PositionBoxTask` of this
    task; its target may stay unset.

    Args:
        target: Target position (3,) (m), world frame; None to set it later.
        gain: ``K`` (1/s).
        mask: Three flags for ``[x, y, z]`` (e.g. ``(1, 1, 0)``: the ground projection).
        name: Name in the stack.

    Raises:
        InvalidInput: on a bad target or mask; when evaluated on a robot of zero mass.
    """

    def __init__(
        self,
        target: ArrayLike | None = None,
        gain: float = 10.0,
        mask: Sequence[Any] = (True, True, True),
        name: str = "com",
    ):
        super().__init__(name, gain)
        self.rows = as_mask(f"{name}.mask", mask, _COM_ROW_NAMES)
        self.mask = tuple(bool(r in self.rows) for r in range(3))
        self.target: FloatArray | None = None
        if target is not None:
            self.set_target(target)
        self._robot: Robot | None = None
        self._data: Any = None

    def set_target(self, target: ArrayLike) -> None:
        """Set the target position (3,) (m), world frame."""
        self.target = as_vector(f"{self.name}.target", target, 3)

    def set_target_from_configuration(self, robot: Robot, q: ArrayLike) -> None:
        """Set the target to the centre of mass at configuration ``q`` (nq,)."""
        data = robot.model.createData()
        model_q = _model_q(robot, as_vector("q", q, robot.nq))
        self.set_target(np.array(pin.centerOfMass(robot.model, data, model_q), dtype=float))

    def _com(self, grasp: Grasp, state: SystemState) -> tuple[FloatArray, FloatArray]:
        """``(c (3,), J_c (3, nv))`` at the state, read-only, cached in the state."""
        robot = grasp.robot
        return state.memo(_COM_KEY, robot, lambda: self._compute(robot, state.q), object_free=True)

    def _compute(self, robot: Robot, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._robot is not robot:
            if not pin.computeTotalMass(robot.model) > 0.0:
                raise InvalidInput(f"{self.name}: robot {robot.name!r} has no mass")
            self._robot, self._data = robot, robot.model.createData()
        model, data = robot.model, self._data
        J_model = np.asarray(pin.jacobianCenterOfMass(model, data, _model_q(robot, q)))
        com = np.array(data.com[0], dtype=float)
        J = np.array(_actuated(robot, J_model), dtype=float)
        com.setflags(write=False)
        J.setflags(write=False)
        return com, J

    def position(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """The centre of mass ``c`` (3,) (m), world frame."""
        return np.array(self._com(grasp, state)[0])

    def position_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``dc/dq~`` (3, n) (zero on the contact variables)."""
        return pad_columns(self._com(grasp, state)[1], grasp.n)

    def _require_target(self) -> FloatArray:
        if self.target is None:
            raise InvalidInput(f"{self.name} has no target: call set_target() first")
        return self.target

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``c_t - c`` (kept rows)."""
        return (self._require_target() - self._com(grasp, state)[0])[self.rows]

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``J_c`` (kept rows, n columns)."""
        return pad_columns(self._com(grasp, state)[1][self.rows], grasp.n)

    def __repr__(self) -> str:
        return f"ComTask(name={self.name!r}, gain={self.gain}, mask={self.mask})"


def _model_q(robot: Robot, q: FloatArray) -> FloatArray:
    """The Pinocchio model configuration of controller coordinates ``q``.

    ``robot.model_configuration(q)`` where the robot has it (couplings, locked joints), else
    ``q`` itself (an uncoupled robot, whose coordinates are Pinocchio's).
    """
    convert = getattr(robot, "model_configuration", None)
    return np.asarray(q if convert is None else convert(q), dtype=float)


def _actuated(robot: Robot, J_model: FloatArray) -> FloatArray:
    """A (k, model nv) Jacobian in the controller's columns (``robot.actuated_columns``)."""
    convert = getattr(robot, "actuated_columns", None)
    return J_model if convert is None else np.asarray(convert(J_model), dtype=float)
