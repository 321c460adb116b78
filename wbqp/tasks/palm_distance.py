"""Keep a palm outside a surface around the object (eq. 26)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows


class PalmDistanceTask(Task):
    """Palm centroid outside the ellipsoid ``S: F(p) = sum_k (p_k / a_k)^2 - 1 = 0`` (eq. 26).

    ``p = R_o^T (p_palm - o_o)`` is the palm centroid in the (desired) object frame; ``F < 0``
    inside. QP inequality: ``grad F . pdot >= -K F`` (``F`` may not decrease inside and is
    pushed back to zero); ``pdot = R_o^T J_palm qdot``. An infinite semi-axis drops that
    coordinate (an elliptic cylinder, the planar case). For the projection law the task is
    active while ``F < 0``, with error ``-F`` (the paper's ``sigma_P = F`` inside).

    Args:
        palm: Palm frame name.
        semi_axes: ``(a_x, a_y, a_z)`` (m); ``a_z = inf`` for the planar case.
        gain: ``K`` (1/s).
        name: Name in the stack (default ``palm_distance_<palm>``).
    """

    inequality = True

    def __init__(
        self,
        palm: str,
        semi_axes: Sequence[float] = (0.10, 0.07, np.inf),
        gain: float = 5.0,
        name: str | None = None,
    ):
        super().__init__(name or f"palm_distance_{palm}", gain)
        axes = np.asarray(semi_axes, dtype=float)
        if axes.shape != (3,) or np.any(~(axes > 0)):
            raise InvalidInput(f"semi_axes must be three positive lengths, got {semi_axes!r}")
        self.palm = palm
        self.inverse_squares = 1.0 / axes**2
        self._key = f"palm_local:{palm}"  # a function of the state and the robot alone

    def _local(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``p = R_o^T (p_palm - o_o)`` (3,), read-only, cached in the state."""
        return state.memo(self._key, grasp.robot, lambda: self._compute_local(grasp, state))

    def _compute_local(self, grasp: Grasp, state: SystemState) -> FloatArray:
        robot = grasp.robot
        robot.update(state.q)
        p = robot._frame(robot.frame_id(self.palm))[1]
        local = state.object_rotation.T @ (p - state.object_position)
        local.setflags(write=False)
        return local

    def value(self, grasp: Grasp, state: SystemState) -> float:
        """``F(p)``: negative inside ``S``."""
        p = self._local(grasp, state)
        return float(self.inverse_squares @ p**2 - 1.0)

    def compute_error(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``[-F]``: positive inside ``S``."""
        return np.array([-self.value(grasp, state)])

    def compute_jacobian(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``dF/dq~ = grad F^T R_o^T J_palm`` (1, n)."""
        p = self._local(grasp, state)
        gradient = 2.0 * self.inverse_squares * p
        J = np.zeros((1, grasp.n))
        robot = grasp.robot
        robot.update(state.q)
        J_palm = robot._frame(robot.frame_id(self.palm))[2][:3]
        J[0, : robot.nv] = gradient @ state.object_rotation.T @ J_palm
        return J

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``dF/dq~ . q~dot >= -K F``."""
        lower = self.gain * self.compute_error(grasp, state)
        return TaskRows(self.compute_jacobian(grasp, state), lower, np.full(1, np.inf))

    def is_active(self, grasp: Grasp, state: SystemState) -> bool:
        """Whether the palm is inside ``S``."""
        return self.value(grasp, state) < 0.0
