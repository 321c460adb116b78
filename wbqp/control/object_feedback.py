r"""Closing stage 1 on the measured object pose (an outer loop; not in the paper).

Stage 1 integrates a kinematic model in which the object moves only with the fingertips. On
a physical plant it also moves by itself: a sliding tip loses contact for a moment, the
holding forces do not cancel exactly, the regularised friction creeps under a steady load.
Nothing in stage 1 sees that drift. This outer loop does: it moves stage 1's object
reference against the measured error, so that the fingers carry the real object back.

With the desired pose ``(p_d, R_d)`` (held by the scenario) and the measured one
``(p_m, R_m)``, each tick of period ``dt``

.. math::

    e = \begin{bmatrix} p_d - p_m \\ \log(R_d R_m^T) \end{bmatrix}, \qquad
    c \leftarrow c + k\,dt\,e, \qquad
    p_r = p_d + c_p, \quad R_r = \exp(c_o) R_d, \quad \dot x_r = k e,

(rotation vectors in the world frame) and ``(p_r, R_r, \dot x_r)`` becomes the reference of
the main task (:meth:`Controller.set_object_reference`). It is an integral action: in
steady state the measured pose equals the desired one whatever the offset between the
real object and stage 1's model of it.

The desired pose follows the phase script: when something else moved the controller's
object reference since the feedback last set it (a ``trajectory`` phase sets one every tick,
:mod:`wbqp.control.phases`), that reference becomes the desired pose ``(p_d, R_d)`` and its
twist ``\dot x_d`` the feedforward, ``\dot x_r = \dot x_d + k e``.
:func:`wbqp.simulate` calls :meth:`ObjectPoseFeedback.before_tick` after the phase
supervisor and before stage 1's step (so the correction reaches a reference the phase has
just set) and the feedback itself after each measurement.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_scalar, as_vector
from ..errors import InvalidInput, ObjectLost
from ..model.rotations import exp3, log3, matrix_from_quaternion

FloatArray = NDArray[np.float64]


class ObjectPoseFeedback:
    """Integral feedback of the measured object pose into stage 1's object reference.

    Call it after each plant measurement (:func:`wbqp.simulate` does, as its
    ``on_measurement`` hook): it updates the controller's object reference for the next tick.

    Args:
        gain: ``k`` (1/s), the integral gain; 0 leaves the reference at the desired pose.
        desired_rotation: ``R_d`` (3, 3).
        desired_position: ``p_d`` (3,) (m).
        dt: Period of the calls (s), the controller's tick.
        lost_distance: Position error (m) beyond which the object counts as lost.
        lost_angle: Orientation error (rad) beyond which the object counts as lost.

    Raises:
        InvalidInput: for a negative or non-finite gain, a non-positive ``dt`` or bound, or
            wrong shapes.
    """

    def __init__(
        self,
        gain: float,
        desired_rotation: ArrayLike,
        desired_position: ArrayLike,
        dt: float,
        lost_distance: float = 0.02,
        lost_angle: float = 0.35,
    ):
        self.gain = as_scalar("gain", gain, nonnegative=True)
        self.dt = as_scalar("dt", dt, positive=True)
        self.lost_distance = as_scalar("lost_distance", lost_distance, positive=True)
        self.lost_angle = as_scalar("lost_angle", lost_angle, positive=True)
        R = np.asarray(desired_rotation, dtype=float)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise InvalidInput(f"desired_rotation must be a finite (3, 3) matrix, got {R!r}")
        self.desired_rotation = R.copy()
        self.desired_position = as_vector("desired_position", desired_position, 3).copy()
        self.desired_velocity = np.zeros(6)
        """``xdot_d`` (6,) (m/s, rad/s): the desired pose's twist (the phase script's)."""
        self.correction = np.zeros(6)
        """``c = [c_p; c_o]`` (6,) (m, rad): the reference's offset from the desired pose."""
        self.error = np.zeros(6)
        """The last measured error ``e`` (6,) (m, rad)."""
        self._applied: tuple[FloatArray, FloatArray] | None = None  # the reference last set

    @classmethod
    def at_reference(cls, controller: Any, gain: float) -> ObjectPoseFeedback:
        """Hold the controller's current object reference as the desired pose."""
        state = controller.state
        return cls(gain, state.object_rotation, state.object_position, controller.dt)

    def reference(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Stage 1's object reference ``(R_r, p_r, xdot_r)`` from the current correction."""
        R = exp3(self.correction[3:]) @ self.desired_rotation
        p = self.desired_position + self.correction[:3]
        xdot = self.gain * self.error
        if self.desired_velocity.any():
            xdot = xdot + self.desired_velocity
        return R, p, xdot

    def follow(self, controller: Any) -> bool:
        """Take the controller's object reference as the desired pose if another moved it.

        Returns whether it did: the reference is not the one the feedback set last (nor,
        before the first, the desired pose it started with).
        """
        state = controller.state
        R, p = state.object_rotation, state.object_position
        seen = self._applied or (self.desired_rotation, self.desired_position)
        if (R is seen[0] or np.array_equal(R, seen[0])) and (
            p is seen[1] or np.array_equal(p, seen[1])
        ):
            return False
        self.desired_rotation = np.array(R, dtype=float)
        self.desired_position = np.array(p, dtype=float)
        self.desired_velocity = np.array(state.object_velocity, dtype=float)
        return True

    def before_tick(self, t: float, controller: Any) -> None:
        """Before stage 1's step at ``t``: correct a reference the phase script just moved."""
        if self.follow(controller):
            self._set(controller)

    def _set(self, controller: Any) -> None:
        R, p, xdot = self.reference()
        controller.set_object_reference(R, p, xdot)
        state = controller.state
        self._applied = (state.object_rotation, state.object_position)

    def update(self, position: ArrayLike, quaternion: ArrayLike) -> None:
        """Advance the integral with a measured pose (position, quaternion x, y, z, w).

        Raises:
            ObjectLost: if the error exceeds ``lost_distance`` or ``lost_angle`` (the
                correction is then left as it was: no reference chases a lost object).
        """
        p_m = as_vector("position", position, 3)
        R_m = matrix_from_quaternion(as_vector("quaternion", quaternion, 4))
        error = np.concatenate([self.desired_position - p_m, log3(self.desired_rotation @ R_m.T)])
        e0, e1, e2, e3, e4, e5 = error.tolist()
        distance, angle = (
            math.sqrt(e0 * e0 + e1 * e1 + e2 * e2),
            math.sqrt(e3 * e3 + e4 * e4 + e5 * e5),
        )
        if distance > self.lost_distance or angle > self.lost_angle:
            raise ObjectLost(
                f"object lost: {distance * 1e3:.1f} mm and {angle:.3f} rad from its desired "
                f"pose (bounds {self.lost_distance * 1e3:.1f} mm, {self.lost_angle:.3f} rad)"
            )
        self.error = error
        self.correction = self.correction + self.gain * self.dt * self.error

    def __call__(self, measurement: Any, controller: Any) -> None:
        """The ``on_measurement`` hook of :func:`wbqp.simulate`: update, then set the reference.

        The error is measured against the desired pose of the tick (:meth:`follow`).
        """
        self.follow(controller)
        self.update(measurement.object_position, measurement.object_quaternion)
        self._set(controller)


def object_feedback_from_scenario(scenario: Any, controller: Any) -> ObjectPoseFeedback | None:
    """The feedback of a scenario's ``[bullet] object_feedback`` gain, or None when it is 0.

    The desired pose is the controller's current object reference (call it after ``reset``).
    """
    from ..scenario import OPTIONAL_SCHEMA

    data = getattr(scenario, "data", scenario)
    default = OPTIONAL_SCHEMA["bullet"]["object_feedback"].default
    gain = float(data.get("bullet", {}).get("object_feedback", default))
    return ObjectPoseFeedback.at_reference(controller, gain) if gain > 0.0 else None
