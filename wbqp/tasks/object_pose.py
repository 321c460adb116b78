"""The main task: every active chain's object pose to the desired one (eqs. 11-12)."""

from __future__ import annotations

from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows


class ObjectPoseTask(Task):
    """Closed-loop inverse kinematics of the object pose through every extended finger.

    Rows (eq. 12): ``J~ q~dot = G^T (v~_od + K_o e~_o)`` with ``e_oi = [o_d - o_oi;
    log(R_d R_oi^T)]`` the pose error through chain i (the orientation part is the rotation
    vector, world frame). Only the grasp's twist rows are kept (x, y, yaw in the planar case).
    With it met, each chain's error decays as ``e~_o(t) = e~_o(0) exp(-K_o t)``.

    Args:
        gain: ``K_o`` (1/s).
        name: Name in the stack.
    """

    def __init__(self, gain: float = 50.0, name: str = "object_pose"):
        super().__init__(name, gain)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Stacked pose errors ``e~_o`` of the active chains, kept rows."""
        return grasp.object_pose_errors(state)[grasp.rows()]

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``J~`` (kept rows): ``J~ q~dot = G^T v~_o``, so the chain pose moves as ``G^-T J~``."""
        return grasp.evaluate(state).jacobian[grasp.rows()]

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``J~ q~dot = G^T (v~_od + K_o e~_o)``, kept rows."""
        gk = grasp.evaluate(state)
        rows = grasp.rows()
        targets = grasp._pose_targets(state, self.gain)  # the compiled path
        if targets is not None:
            kept = targets[rows]
            return TaskRows(gk.jacobian[rows], kept, kept)
        errors = grasp.object_pose_errors(state)
        target = errors * self.gain
        for r in range(len(grasp.active_indices)):
            block = slice(6 * r, 6 * r + 6)
            target[block] = gk.grasp_transpose[block] @ (state.object_velocity + target[block])
        return TaskRows(gk.jacobian[rows], target[rows], target[rows])
