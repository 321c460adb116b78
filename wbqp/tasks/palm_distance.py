"""Keep a palm outside a surface around the object (eq. 26)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.state import SystemState
from .base import FloatArray, Task, TaskRows

SURFACE_FRAMES = ("object", "palm")
"""Where the ellipsoid ``S`` of :class:`PalmDistanceTask` is fixed."""


class PalmDistanceTask(Task):
    """Palm centroid outside the ellipsoid ``S: F(p) = sum_k (p_k / a_k)^2 - 1 = 0`` (eq. 26).

    Eq. 26 as in the paper (``surface_frame="object"``, the default): ``S`` surrounds the
    object and is fixed in the (desired) object frame, and ``p = R_o^T (c - o_o)`` is the
    palm centroid ``c`` in that frame; ``F < 0`` inside. ``c = p_palm + R_palm offset`` is a
    point fixed in the palm frame (``offset = 0``: the palm frame's origin, as on the planar
    robot, whose palm frames sit at the branch point). Its rate is
    ``pdot = R_o^T (J_v - [R_palm offset]x J_omega) qdot``.

    ``surface_frame="palm"`` is the same condition seen from the hand: ``S`` is fixed in the
    palm frame, centred at ``c``, and ``p = R_palm^T (o_o - c)`` is the object's origin in
    it; ``pdot = R_palm^T (-J_v + [o_o - p_palm]x J_omega) qdot``. It suits a flat palm (a
    3-D hand such as Alex's, palm normal +y of ``*_thumb_base``): an ellipsoid flattened
    along the palm normal, its semi-axes the palm's half-extents plus the object's radius.
    With a sphere ``S`` of radius ``a`` both frames give the same ``F``.

    QP inequality: ``grad F . pdot >= -K F`` (``F`` may not decrease inside and is pushed
    back to zero). An infinite semi-axis drops that coordinate (an elliptic cylinder, the
    planar case). For the projection law the task is active while ``F < 0``, with error
    ``-F`` (the paper's ``sigma_P = F`` inside). The object pose is the reference (no
    ``q~`` dependence): the ``eta`` columns are zero.

    Args:
        palm: Palm frame name.
        semi_axes: ``(a_x, a_y, a_z)`` (m) of ``S`` in its frame; ``a_z = inf`` for the planar
            case.
        gain: ``K`` (1/s).
        name: Name in the stack (default ``palm_distance_<palm>``).
        offset: The palm centroid in the palm frame (m), default the origin. Alex: the
            centroid of the palm mesh's convex hull is (22.9, -10.0, -22.9) mm in
            ``Left_thumb_base`` and (-22.9, -10.0, -22.9) mm in ``Right_thumb_base``.
        surface_frame: ``"object"`` (eq. 26: ``S`` around the object) or ``"palm"``.

    Raises:
        InvalidInput: for semi-axes that are not three positive lengths, an offset that is
            not three finite numbers, or an unknown ``surface_frame``.
    """

    inequality = True

    def __init__(
        self,
        palm: str,
        semi_axes: Sequence[float] = (0.10, 0.07, np.inf),
        gain: float = 5.0,
        name: str | None = None,
        offset: Sequence[float] = (0.0, 0.0, 0.0),
        surface_frame: str = "object",
    ):
        super().__init__(name or f"palm_distance_{palm}", gain)
        axes = np.asarray(semi_axes, dtype=float)
        if axes.shape != (3,) or np.any(~(axes > 0)):
            raise InvalidInput(f"semi_axes must be three positive lengths, got {semi_axes!r}")
        point = np.asarray(offset, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise InvalidInput(f"offset must be three finite lengths (m), got {offset!r}")
        if surface_frame not in SURFACE_FRAMES:
            raise InvalidInput(
                f"surface_frame must be one of {', '.join(SURFACE_FRAMES)}, got {surface_frame!r}"
            )
        self.palm = palm
        self.inverse_squares = 1.0 / axes**2
        self._inverse_squares = tuple(self.inverse_squares.tolist())
        self.offset = point
        self.surface_frame = surface_frame
        self._centred = not np.any(point)  # the palm frame's origin (the planar path)
        if surface_frame == "object" and self._centred:
            self._key = f"palm_local:{palm}"  # a function of the state and the robot alone
        else:
            self._key = f"palm_local:{palm}:{surface_frame}:{tuple(point.tolist())}"

    def _local(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """``p`` (3,) in the frame of ``S``, read-only, cached in the state."""
        return state.memo(self._key, grasp.robot, lambda: self._compute_local(grasp, state))

    def _compute_local(self, grasp: Grasp, state: SystemState) -> FloatArray:
        robot = grasp.robot
        robot.update(state.q)
        R, p = robot._frame(robot.frame_id(self.palm))[:2]
        centre = p if self._centred else p + R @ self.offset
        if self.surface_frame == "object":
            local = state.object_rotation.T @ (centre - state.object_position)
        else:
            local = R.T @ (state.object_position - centre)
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
        """``dF/dq~ = grad F^T dp/dq`` (1, n), ``dp/dq`` as in the class docstring."""
        p = self._local(grasp, state)
        gradient = 2.0 * self.inverse_squares * p
        J = np.zeros((1, grasp.n))
        robot = grasp.robot
        robot.update(state.q)
        R, origin, J_frame = robot._frame(robot.frame_id(self.palm))
        if self.surface_frame == "object" and self._centred:
            J[0, : robot.nv] = gradient @ state.object_rotation.T @ J_frame[:3]
            return J
        if self.surface_frame == "object":
            lever = R @ self.offset  # c - p_palm
            J_point = J_frame[:3] - _skew(lever) @ J_frame[3:]
            J[0, : robot.nv] = gradient @ state.object_rotation.T @ J_point
            return J
        J_local = -J_frame[:3] + _skew(state.object_position - origin) @ J_frame[3:]
        J[0, : robot.nv] = (gradient @ R.T) @ J_local
        return J

    def compute_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """``dF/dq~ . q~dot >= -K F``."""
        if (
            self.surface_frame == "object"
            and self._centred
            and type(self)._keeps(PalmDistanceTask, "compute_error", "compute_jacobian", "value")
        ):
            return self._centred_rows(grasp, state)
        lower = self.gain * self.compute_error(grasp, state)
        return TaskRows(self.compute_jacobian(grasp, state), lower, np.full(1, np.inf))

    def _centred_rows(self, grasp: Grasp, state: SystemState) -> TaskRows:
        """:meth:`compute_rows` of ``S`` in the object frame around the palm frame's origin.

        The same formulas in one pass on floats: ``F`` and ``grad F`` from one ``p``, then
        ``(grad F^T R_o^T) J_v`` as one vector-matrix product.
        """
        p0, p1, p2 = self._local(grasp, state).tolist()
        i0, i1, i2 = self._inverse_squares
        value = (i0 * p0 * p0 + i1 * p1 * p1 + i2 * p2 * p2) - 1.0
        g0, g1, g2 = 2.0 * i0 * p0, 2.0 * i1 * p1, 2.0 * i2 * p2  # grad F
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = state.object_rotation.tolist()
        w = np.array(  # grad F^T R_o^T
            (g0 * r00 + g1 * r01 + g2 * r02, g0 * r10 + g1 * r11 + g2 * r12,
             g0 * r20 + g1 * r21 + g2 * r22)
        )  # fmt: skip
        robot = grasp.robot
        robot.update(state.q)
        J_frame = robot._frame(robot.frame_id(self.palm))[2]
        J = np.zeros((1, grasp.n))
        J[0, : robot.nv] = w @ J_frame[:3]
        return TaskRows(J, np.array([self.gain * -value]), np.full(1, np.inf))

    def is_active(self, grasp: Grasp, state: SystemState) -> bool:
        """Whether the palm is inside ``S``."""
        return self.value(grasp, state) < 0.0


def _skew(a: FloatArray) -> FloatArray:
    """``S(a)`` with ``S(a) b = a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
