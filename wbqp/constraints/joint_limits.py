"""Joint position and velocity limits: velocity-damper rows and the cost of eq. 27."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar, as_vector
from ..errors import InvalidInput
from ..model.grasp import Grasp
from ..model.robot import Robot
from ..model.state import SystemState
from ..tasks.base import TaskRows
from ._common import band_excess, check_dt, check_gain, exponential_band_cost
from .base import Constraint


class JointLimits(Constraint):
    """Keep every joint inside a safe band ``[lower, upper]`` and under its velocity limit.

    Hard rows (joint columns only; the ``eta`` columns are zero), per joint ``j``:
    ``clip((lower_j - q_j)/T_h, -v_j, v_j) <= qdot_j <= clip((upper_j - q_j)/T_h, -v_j, v_j)``.
    ``T_h`` is the horizon (s): ``horizon`` if given, else ``dt / gain``, i.e. each tick may
    close at most the fraction ``gain`` of the remaining gap (``gain = 0.2``: 5 control
    periods, 10 ms at 2 ms). Clipping both bounds into ``[-v_j, v_j]`` keeps every row
    consistent (``lower <= upper``) and feasible; outside the band the row asks the joint to
    come back (``lower > 0`` below the band, ``upper < 0`` above it), at most at ``v_j``.

    Cost (eq. 27, as corrected in docs/math.md):
    ``C = sum_j c_j``, ``c_j = k (exp(delta (q_j - q_lim)^2) - 1)`` outside the band (``q_lim``
    the violated limit), 0 inside. It is C1 at the limit (the printed ``k exp(..) - 1`` jumps
    from 0 to ``k - 1``). Gradient: ``2 k delta (q_j - q_lim) exp(delta (q_j - q_lim)^2)``.

    Args:
        name: Name in the stack.
        lower: Lower safe limits (rad), scalar or one per 1-DOF joint (nv on a
            fixed-base robot); default: the robot's limits.
        upper: Upper safe limits (rad), scalar or one per 1-DOF joint (nv on a
            fixed-base robot); default: the robot's limits.
        horizon: ``T_h`` (s) of the position damper; None: ``dt / gain``.
        velocity_limits: ``v_j`` (rad/s), scalar or one per 1-DOF joint; default: the
            robot's (entries <= 0 or non-finite, i.e. unspecified in the URDF, mean no limit).
        k: Cost gain ``k_j`` (dimensionless cost units), eq. 27.
        delta: Cost steepness ``delta`` (1/rad^2), eq. 27.
        weight: ``gamma_c`` in ``C_Sigma`` (eq. 15).
        gain: Damper gain in (0, 1] used when ``horizon`` is None.

    Raises:
        InvalidInput: on a band with ``lower > upper``, a non-positive horizon or velocity
            limit, a negative ``k`` or a non-positive ``delta`` (the message names the value).
    """

    def __init__(
        self,
        name: str = "joint_limits",
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        horizon: float | None = None,
        velocity_limits: ArrayLike | None = None,
        k: float = 5.0,
        delta: float = 2.0,
        weight: float = 1.0,
        gain: float = 0.2,
    ):
        super().__init__(name, weight)
        self.lower = None if lower is None else _as_limits(f"{name}.lower", lower)
        self.upper = None if upper is None else _as_limits(f"{name}.upper", upper)
        if self.lower is not None and self.upper is not None:
            _check_band(name, *np.broadcast_arrays(self.lower, self.upper))
        self.horizon = (
            None if horizon is None else as_scalar(f"{name}.horizon", horizon, positive=True)
        )
        self.velocity_limits = None
        if velocity_limits is not None:
            self.velocity_limits = _as_limits(f"{name}.velocity_limits", velocity_limits)
            bad = np.flatnonzero(~(self.velocity_limits > 0.0))
            if bad.size:
                raise InvalidInput(
                    f"{name}.velocity_limits must be > 0, got "
                    f"{float(np.atleast_1d(self.velocity_limits)[bad[0]])} at index {int(bad[0])}"
                )
        self.k = as_scalar(f"{name}.k", k, nonnegative=True)
        self.delta = as_scalar(f"{name}.delta", delta, positive=True)
        self.gain = check_gain(f"{name}.gain", gain)
        self._resolved: tuple[Robot, FloatArray, FloatArray, FloatArray] | None = None

    @classmethod
    def band(
        cls, robot: Robot, degrees: float = 110.0, margin: float = 0.0, **kwargs: Any
    ) -> JointLimits:
        """A symmetric safe band ``[-degrees, +degrees]`` on every joint (CASE_STUDY: 110 deg).

        The band is intersected with the robot's own limits, so it never lies outside them,
        then shrunk by ``margin`` at both ends: a margin keeps the controller that far from
        every limit, so a plant that enforces the limits as hard stops (PyBullet) never
        reaches them. A joint whose range is narrower than twice the margin gets the single
        point at its centre.

        Args:
            robot: The robot (for its joint count and limits).
            degrees: Half-width of the band (deg), > 0.
            margin: Distance kept from each end (rad), >= 0.
            **kwargs: Other :class:`JointLimits` arguments.
        """
        half = math.radians(as_scalar("degrees", degrees, positive=True))
        margin = as_scalar("margin", margin, nonnegative=True)
        q_indices = robot.scalar_joints[0]
        lower = np.maximum(-half, robot.lower_limits[q_indices])
        upper = np.minimum(half, robot.upper_limits[q_indices])
        if margin > 0.0:
            lower, upper = lower + margin, upper - margin
            middle = 0.5 * (lower + upper)
            narrow = lower > upper
            lower, upper = np.where(narrow, middle, lower), np.where(narrow, middle, upper)
        return cls(lower=lower, upper=upper, **kwargs)

    # ----------------------------------------------------------------------------- contract

    def limits(self, robot: Robot) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(lower, upper, velocity)`` of the 1-DOF joints, resolved once per robot.

        One entry per joint of :attr:`Robot.scalar_joints` (every joint of a fixed-base
        robot; a free-flyer root has no limits and gets no row).
        """
        if self._resolved is not None and self._resolved[0] is robot:
            return self._resolved[1], self._resolved[2], self._resolved[3]
        q_indices, v_indices = robot.scalar_joints
        nv = v_indices.size
        lower = _fit(
            self.name,
            "lower",
            robot.lower_limits[q_indices] if self.lower is None else self.lower,
            nv,
        )
        upper = _fit(
            self.name,
            "upper",
            robot.upper_limits[q_indices] if self.upper is None else self.upper,
            nv,
        )
        _check_band(self.name, lower, upper)
        if self.velocity_limits is None:
            velocity = robot.velocity_limits[v_indices].astype(float)
            velocity[~(np.isfinite(velocity) & (velocity > 0.0))] = np.inf
        else:
            velocity = _fit(self.name, "velocity_limits", self.velocity_limits, nv)
        for array in (lower, upper, velocity):
            array.setflags(write=False)
        self._resolved = (robot, lower, upper, velocity)
        return lower, upper, velocity

    def compute_rows(self, grasp: Grasp, state: SystemState, dt: float) -> TaskRows:
        """Velocity-damper and velocity-limit rows on the joint columns (see the class doc)."""
        dt = check_dt(dt)
        lower, upper, velocity = self.limits(grasp.robot)
        horizon = self.horizon if self.horizon is not None else dt / self.gain
        q = self._limited_q(grasp.robot, state.q)
        # np.clip's values (its minimum(maximum(.))), without its Python wrapper
        bound = -velocity
        row_lower = np.minimum(np.maximum((lower - q) / horizon, bound), velocity)
        row_upper = np.minimum(np.maximum((upper - q) / horizon, bound), velocity)
        return TaskRows(grasp.robot.joint_selection(grasp.n), row_lower, row_upper)

    def cost(self, grasp: Grasp, state: SystemState) -> float:
        """``sum_j c_j`` of eq. 27 (corrected), zero inside the band."""
        lower, upper, _ = self.limits(grasp.robot)
        q = self._limited_q(grasp.robot, state.q)
        value, _ = exponential_band_cost(band_excess(q, lower, upper), self.k, self.delta)
        return float(value.sum())

    def cost_gradient(self, grasp: Grasp, state: SystemState) -> FloatArray:
        """Exact gradient over ``q~`` (n,): ``dc_j/dq_j`` on the joints, 0 on ``eta``."""
        lower, upper, _ = self.limits(grasp.robot)
        q = self._limited_q(grasp.robot, state.q)
        _, slope = exponential_band_cost(band_excess(q, lower, upper), self.k, self.delta)
        gradient = np.zeros(grasp.n)
        gradient[grasp.robot.scalar_joints[1]] = slope
        return gradient

    @staticmethod
    def _limited_q(robot: Robot, q: FloatArray) -> FloatArray:
        """The positions of the limited (1-DOF) joints: ``q`` itself on a fixed-base robot."""
        q_indices = robot.scalar_joints[0]
        return q if q_indices.size == q.size else q[q_indices]


def _as_limits(name: str, value: ArrayLike) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.array(as_scalar(name, float(array)))
    return as_vector(name, array)


def _fit(name: str, what: str, value: FloatArray, size: int) -> FloatArray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full(size, float(array))
    if array.shape != (size,):
        raise InvalidInput(
            f"{name}.{what} must be a scalar or have length {size}, got {array.shape[0]}"
        )
    return array.astype(float).copy()


def _check_band(name: str, lower: FloatArray, upper: FloatArray) -> None:
    bad = np.flatnonzero(np.atleast_1d(lower > upper))
    if bad.size:
        j = int(bad[0])
        lo, up = np.atleast_1d(lower)[j], np.atleast_1d(upper)[j]
        raise InvalidInput(
            f"{name}: band has lower > upper at joint {j}: lower = {float(lo)}, upper = {float(up)}"
        )
