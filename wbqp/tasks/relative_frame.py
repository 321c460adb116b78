"""Pose of one frame relative to another (e.g. the two palms)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.rotations import skew
from ..model.state import SystemState
from ._pose import PoseTask, check_frame_name


class RelativeFrameTask(PoseTask):
    """``J q~dot = K e`` for the pose of ``frame`` expressed in ``root``.

    With the world poses ``(R_r, p_r)`` of the root and ``(R_f, p_f)`` of the frame, the
    relative pose is ``R = R_r^T R_f``, ``p = R_r^T (p_f - p_r)``, and its velocity in root
    axes is ``v = R_r^T (J_v,f - J_v,r + [p_f - p_r]_x J_w,r) qdot``,
    ``omega = R_r^T (J_w,f - J_w,r) qdot`` (``LOCAL_WORLD_ALIGNED`` Jacobians of both
    frames). The error and the exact Jacobian are those of :class:`~wbqp.tasks.FrameTask`
    with the root in place of the world:

    - ``axes="root"``: ``e = [p_t - p; log3(R_t R^T)]`` in root axes;
    - ``axes="local"``: ``e = [R^T (p_t - p); log3(R^T R_t)]`` in the frame's own axes.

    A relative position kept inside a box (root axes) is a
    :class:`~wbqp.tasks.PositionBoxTask` of this task.

    Args:
        frame: The moving frame.
        root: The frame the pose is expressed in (must differ from ``frame``).
        target: Target pose of ``frame`` in ``root`` (``pinocchio.SE3`` or ``(R, p)``), or
            None to set it later.
        gain: ``K`` (1/s).
        mask: Six flags for ``[x, y, z, rx, ry, rz]``.
        axes: ``"root"`` or ``"local"``.
        name: Name in the stack (default ``relative_<frame>_in_<root>``).

    Raises:
        InvalidInput: on a bad target, mask or axes, or ``frame == root``.
        UnknownFrame: when evaluated on a robot without either frame.
    """

    def __init__(
        self,
        frame: str,
        root: str,
        target: Any = None,
        gain: float = 10.0,
        mask: Sequence[Any] = (True,) * 6,
        axes: str = "root",
        name: str | None = None,
    ):
        self.frame = check_frame_name("frame", frame)
        self.root = check_frame_name("root", root)
        if frame == root:
            raise InvalidInput(f"frame and root must differ, both are {frame!r}")
        super().__init__(name or f"relative_{frame}_in_{root}", target, gain, mask, axes, "root")

    def set_target_from_configuration(self, robot: Robot, q: ArrayLike) -> None:
        """Set the target to the relative pose at configuration ``q`` (nq,).

        Raises:
            UnknownFrame: if the robot lacks either frame.
        """
        R_r, p_r = robot.frame_pose(self.root, q)
        R_f, p_f = robot.frame_pose(self.frame, q)
        self.set_target((R_r.T @ R_f, R_r.T @ (p_f - p_r)))

    def _kinematics(
        self, grasp: Grasp, state: SystemState
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        robot = grasp.robot
        robot.update(state.q)
        R_r, p_r, J_r = robot._frame(robot.frame_id(self.root))
        R_f, p_f, J_f = robot._frame(robot.frame_id(self.frame))
        offset = p_f - p_r
        J = np.empty((6, J_f.shape[1]))
        J[:3] = R_r.T @ (J_f[:3] - J_r[:3] + skew(offset) @ J_r[3:])
        J[3:] = R_r.T @ (J_f[3:] - J_r[3:])
        return R_r.T @ R_f, R_r.T @ offset, J

    def __repr__(self) -> str:
        return (
            f"RelativeFrameTask(frame={self.frame!r}, root={self.root!r}, name={self.name!r}, "
            f"gain={self.gain}, mask={self.mask}, axes={self.axes!r})"
        )
