"""Joint posture regularisation (the lowest level)."""

from __future__ import annotations

from numpy.typing import ArrayLike

from .._validate import as_vector
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task


class PostureTask(Task):
    """``qdot_j = K (q_ref_j - q_j)`` on the 1-DOF joints; the contact variables are left free.

    The task acts on the joints that have a posture: every joint of a fixed-base robot, not a
    free-flyer root (its velocity columns are zero, as in pink). Where a robot has such a
    joint, the error is ``difference(q, q_ref)`` restricted to the 1-DOF joints.

    Args:
        target: Reference posture (nq,) (rad), in the robot's (controller) coordinates.
        gain: ``K`` (1/s).
        name: Name in the stack.
    """

    def __init__(self, target: ArrayLike, gain: float = 1.0, name: str = "posture"):
        super().__init__(name, gain)
        self.target = as_vector("target", target)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``q_ref - q`` on the 1-DOF joints (all of them on a fixed-base robot)."""
        robot = grasp.robot
        if self.target.shape != state.q.shape:
            raise InvalidInput(
                f"{self.name}.target has shape {self.target.shape}, the robot's q {state.q.shape}"
            )
        q_indices, v_indices = robot.scalar_joints
        if q_indices.size == robot.nq:
            return self.target - state.q
        return robot.difference(state.q, self.target)[v_indices]

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Rows of ``[I 0]`` (one per 1-DOF joint, (k, n)), read-only."""
        return grasp.robot.joint_selection(grasp.n)
