"""Pose of any robot frame: position and/or orientation, per-axis mask, world or local axes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from numpy.typing import ArrayLike

from .._validate import FloatArray
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ._pose import PoseTask, check_frame_name


class FrameTask(PoseTask):
    """``J q~dot = K e`` for the world pose ``(R, p)`` of a frame to a target ``(R_t, p_t)``.

    Error (kept rows of ``[x, y, z, rx, ry, rz]``):

    - ``axes="world"``: ``e = [p_t - p; log3(R_t R^T)]``;
    - ``axes="local"``: ``e = [R^T (p_t - p); log3(R^T R_t)]`` (the frame's own axes).

    The Jacobian is exact at any error, with ``edot = -J q~dot`` at a fixed target: from the
    frame's ``LOCAL_WORLD_ALIGNED`` Jacobian ``[J_v; J_w]``, world axes give
    ``J = [J_v; Jlog3(R_t R^T) J_w]`` and local axes
    ``J = [R^T (J_v - [p_t - p]_x J_w); Jlog3(R^T R_t)^T R^T J_w]`` (``Jlog3`` is the inverse
    right Jacobian of SO(3), ``pinocchio.Jlog3``). Met exactly, every kept row decays as
    ``e(t) = e(0) exp(-K t)``. The contact-variable columns are zero.

    A position kept inside a box is a :class:`~wbqp.tasks.PositionBoxTask` of this task
    (:meth:`position` and :meth:`position_jacobian`, world axes); its target may stay unset.

    Args:
        frame: Frame name (any frame of the model; checked when the task is evaluated).
        target: Target world pose, ``pinocchio.SE3`` or ``(R, p)``; None to set it later
            (:meth:`set_target`, :meth:`set_target_from_configuration`).
        gain: ``K`` (1/s).
        mask: Six flags for ``[x, y, z, rx, ry, rz]`` (e.g. ``(1, 1, 1, 0, 0, 0)``: position
            only; ``(1, 1, 0, 0, 0, 1)``: the planar rows).
        axes: ``"world"`` or ``"local"``: the axes of the error rows (and so of the mask).
        name: Name in the stack (default ``frame_<frame>``).

    Raises:
        InvalidInput: on a bad target, mask or axes (the message names the argument).
        UnknownFrame: when evaluated on a robot without the frame.
    """

    def __init__(
        self,
        frame: str,
        target: Any = None,
        gain: float = 10.0,
        mask: Sequence[Any] = (True,) * 6,
        axes: str = "world",
        name: str | None = None,
    ):
        self.frame = check_frame_name("frame", frame)
        super().__init__(name or f"frame_{frame}", target, gain, mask, axes, "world")

    def set_target_from_configuration(self, robot: Robot, q: ArrayLike) -> None:
        """Set the target to the frame's world pose at configuration ``q`` (nq,).

        Raises:
            UnknownFrame: if the robot has no such frame.
        """
        self.set_target(robot.frame_pose(self.frame, q))

    def _kinematics(
        self, grasp: Grasp, state: SystemState
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        robot = grasp.robot
        robot.update(state.q)
        return robot._frame(robot.frame_id(self.frame))

    def __repr__(self) -> str:
        return (
            f"FrameTask(frame={self.frame!r}, name={self.name!r}, gain={self.gain}, "
            f"mask={self.mask}, axes={self.axes!r})"
        )
