"""Stage 2: parallel force/position control of the fingers (paper eq. 13, MATH.md 6).

Stage 1 (:mod:`wbqp.control.clik`) produces joint references ``q_d``, ``qdot_d`` and the
desired normal forces ``f_d``; stage 2 turns them into joint torques. On the joints of
finger ``i`` (the joints between its palm and its fingertip) it applies eq. 13:

``tau_i = J_i^T (k_P dp_i + f_di + k_F df_ni + k_I int df_ni) - k_d qdot_i + g_i(q_i)``

with ``J_i`` the positional Jacobian of fingertip ``i`` over the finger's joints,
``dp_i = p_i(q_d) - p_i(q)`` the fingertip position error between the reference and the
measured configuration, ``f_di = -f_d n_i`` the desired contact force the finger exerts on
the object (``n_i`` the object's outward normal at the contact), ``df_ni = -(f_d - f_m) n_i``
the normal force error as a vector along the normal, ``k_d`` a joint damping and ``g_i`` the
gravity torques (Pinocchio, for generality: zero for the planar robot, whose joint axes are
vertical). The integral is reset whenever the tip has no force demand (``f_d <= 0``) and is
clamped (anti-windup).

The arm joints (everything that is not a finger joint) run computed-torque motion control
from Pinocchio, ``tau = M_aa (k_a e + d_a edot) + g_a``, plus (by default) the feedforward
``J_a^T`` of the fingers' force terms, so that the arm does not yield under the contact
loads the fingers are asked to produce.

The controller is plain numpy/Pinocchio; a plant (``wbqp.plants.bullet``) calls it at its
own rate with the measured state, forces and contact normals.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar, as_vector
from ..errors import InvalidInput
from ..model.robot import Robot

__all__ = ["ForceGains", "ParallelForceController", "TipKinematics"]


@dataclass(frozen=True)
class ForceGains:
    """Gains of stage 2 (not given by the paper: ours to choose).

    Attributes:
        position: ``k_P``, fingertip position stiffness (N/m).
        force: ``k_F``, proportional normal-force gain (dimensionless).
        integral: ``k_I``, integral normal-force gain (1/s).
        damping: ``k_d``, finger joint damping (N m s/rad).
        integral_limit: Bound on ``|k_I int df_n|`` (N), anti-windup.
        arm_stiffness: Arm computed-torque stiffness ``k_a`` (1/s^2).
        arm_damping: Arm computed-torque damping ``d_a`` (1/s).
        arm_force_feedforward: Add ``J_a^T`` of the fingers' force terms on the arm joints.
    """

    position: float = 200.0
    force: float = 0.5
    integral: float = 40.0
    damping: float = 0.01
    integral_limit: float = 5.0
    arm_stiffness: float = 1600.0
    arm_damping: float = 80.0
    arm_force_feedforward: bool = True

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name == "arm_force_feedforward":
                if not isinstance(value, bool):
                    raise InvalidInput(f"arm_force_feedforward must be a bool, got {value!r}")
            else:
                as_scalar(item.name, value, nonnegative=True)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> ForceGains:
        """Gains from a mapping (e.g. a scenario section); missing keys keep their defaults.

        Raises:
            InvalidInput: for an unknown key or an invalid value.
        """
        if not values:
            return cls()
        known = {item.name for item in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise InvalidInput(
                f"unknown stage-2 gain(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
            )
        return cls(**dict(values))


@dataclass(frozen=True)
class TipKinematics:
    """Fingertip kinematics at one configuration (world frame).

    Attributes:
        positions: Fingertip positions (N, 3) (m).
        velocities: Fingertip linear velocities (N, 3) (m/s).
        jacobians: Fingertip twist Jacobians ``[linear; angular]`` (N, 6, nv),
            ``LOCAL_WORLD_ALIGNED``, all columns.
    """

    positions: FloatArray
    velocities: FloatArray
    jacobians: FloatArray


class ParallelForceController:
    """Stage 2: eq. 13 on the finger joints, computed torque on the arm joints.

    Args:
        robot: The robot (its Pinocchio model; the controller keeps its own ``data``).
        gains: Stage-2 gains (defaults: :class:`ForceGains`).
        fingertips: Fingertip frames, in the order of the force vectors (default: the
            robot's fingertips).

    Raises:
        UnknownFrame: if a fingertip frame is not in the model.
        InvalidInput: if a fingertip has no palm on its chain (its finger joints are unknown).
    """

    def __init__(
        self,
        robot: Robot,
        gains: ForceGains | None = None,
        fingertips: Sequence[str] | None = None,
    ):
        self.robot = robot
        self.gains = gains if gains is not None else ForceGains()
        self.fingertips: tuple[str, ...] = tuple(
            robot.fingertips if fingertips is None else fingertips
        )
        self._model = robot.model
        self._data = robot.model.createData()  # never touches robot.data's cache
        self._ref_data = robot.model.createData()
        self._frame_ids = [robot.frame_id(t) for t in self.fingertips]
        fingers: list[np.ndarray] = []
        for tip in self.fingertips:
            palm = robot.palm_of(tip)
            if palm is None:
                raise InvalidInput(f"fingertip {tip!r} has no palm on its chain")
            chain, palm_chain = robot.chain_indices(tip), robot.chain_indices(palm)
            fingers.append(np.array(chain[palm_chain.size :], dtype=np.intp))
        self.finger_joints: tuple[np.ndarray, ...] = tuple(fingers)
        in_finger = np.zeros(robot.nv, dtype=bool)
        for columns in fingers:
            in_finger[columns] = True
        self.arm_joints: np.ndarray = np.flatnonzero(~in_finger)
        self._finger_mask = np.zeros((len(fingers), robot.nv))
        for k, columns in enumerate(fingers):
            self._finger_mask[k, columns] = 1.0
        self._finger_columns = in_finger.astype(float)
        self._arm_block = np.ix_(self.arm_joints, self.arm_joints)
        self._arm_lower = np.tril_indices(self.arm_joints.size, -1)
        self._integral = np.zeros(len(self.fingertips))
        self._ref_key = b""
        self._ref_positions = np.zeros((len(self.fingertips), 3))

    def reset(self) -> None:
        """Clear the force integrators."""
        self._integral[:] = 0.0

    @property
    def integral(self) -> FloatArray:
        """The force-error integrals ``int df_n`` (N s), one per fingertip (a copy)."""
        return self._integral.copy()

    def kinematics(self, q: ArrayLike, qdot: ArrayLike) -> TipKinematics:
        """Fingertip positions, velocities and Jacobians at a measured state.

        Leaves the controller's Pinocchio data at ``q`` (the next :meth:`torques` call with
        ``tips=`` this result reuses it).
        """
        q_arr = np.asarray(q, dtype=float)
        v_arr = np.asarray(qdot, dtype=float)
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q_arr)
        pin.updateFramePlacements(model, data)
        n = len(self._frame_ids)
        positions = np.empty((n, 3))
        jacobians = np.empty((n, 6, model.nv))
        for k, fid in enumerate(self._frame_ids):
            positions[k] = data.oMf[fid].translation
            jacobians[k] = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        velocities = jacobians[:, :3, :] @ v_arr
        return TipKinematics(positions, velocities, jacobians)

    def reference_positions(self, q_ref: ArrayLike) -> FloatArray:
        """Fingertip positions at the reference configuration ``q_d`` (N, 3), cached."""
        q_arr = np.asarray(q_ref, dtype=float)
        key = q_arr.tobytes()
        if key != self._ref_key:
            pin.framesForwardKinematics(self._model, self._ref_data, q_arr)
            for k, fid in enumerate(self._frame_ids):
                self._ref_positions[k] = self._ref_data.oMf[fid].translation
            self._ref_key = key
        return self._ref_positions

    def torques(
        self,
        q: ArrayLike,
        qdot: ArrayLike,
        q_ref: ArrayLike,
        qdot_ref: ArrayLike,
        desired_forces: ArrayLike,
        measured_forces: ArrayLike,
        normals: ArrayLike,
        dt: float,
        tips: TipKinematics | None = None,
    ) -> FloatArray:
        """Joint torques of one control step (eq. 13 on the fingers), advancing the integrals.

        Args:
            q: Measured joint positions (nq,) (rad).
            qdot: Measured joint velocities (nv,) (rad/s).
            q_ref: Reference positions ``q_d`` (nq,) from stage 1.
            qdot_ref: Reference velocities ``qdot_d`` (nv,).
            desired_forces: Desired normal forces ``f_d`` (N,) (N); ``<= 0`` means no force
                control on that tip (position control only, integral reset).
            measured_forces: Sensed normal forces ``f_m`` (N,) (N).
            normals: Outward unit normals of the object at each contact, world frame (N, 3).
            dt: Control period (s), for the integral.
            tips: :meth:`kinematics` at ``(q, qdot)``, if already computed.

        Returns:
            Joint torques (nv,) (N m).
        """
        n_tips = len(self.fingertips)
        return self._torques(
            as_vector("q", q, self.robot.nq),
            as_vector("qdot", qdot, self.robot.nv),
            as_vector("q_ref", q_ref, self.robot.nq),
            as_vector("qdot_ref", qdot_ref, self.robot.nv),
            as_vector("desired_forces", desired_forces, n_tips),
            as_vector("measured_forces", measured_forces, n_tips),
            np.asarray(normals, dtype=float).reshape(n_tips, 3),
            as_scalar("dt", dt, positive=True),
            tips,
        )

    def _torques(
        self,
        q: FloatArray,
        qdot: FloatArray,
        q_ref: FloatArray,
        qdot_ref: FloatArray,
        f_d: FloatArray,
        f_m: FloatArray,
        normals: FloatArray,
        dt: float,
        tips: TipKinematics | None,
    ) -> FloatArray:
        """:meth:`torques` on validated arrays (the plant's per-substep path)."""
        g = self.gains
        if tips is None:
            tips = self.kinematics(q, qdot)
        model, data = self._model, self._data
        active = f_d > 0.0
        error = np.where(active, f_d - f_m, 0.0)
        integral = np.where(active, self._integral + error * dt, 0.0)
        if g.integral > 0.0:
            bound = g.integral_limit / g.integral
            np.clip(integral, -bound, bound, out=integral)
        self._integral = integral
        push = np.where(active, f_d + g.force * error + g.integral * integral, 0.0)
        normal_force = -push[:, None] * normals  # the fingers push against the outward normal
        force = g.position * (self.reference_positions(q_ref) - tips.positions) + normal_force
        J = tips.jacobians[:, :3, :]
        tau = np.einsum("kij,ki->j", J * self._finger_mask[:, None, :], force)
        tau -= g.damping * self._finger_columns * qdot
        arm = self.arm_joints
        if g.arm_force_feedforward:
            tau[arm] += np.einsum("kij,ki->j", J[:, :, arm], normal_force)
        pin.crba(model, data, q)
        mass = data.M[self._arm_block]
        mass[self._arm_lower] = mass.T[self._arm_lower]  # crba fills the upper triangle only
        tau[arm] += mass @ (
            g.arm_stiffness * (q_ref[arm] - q[arm]) + g.arm_damping * (qdot_ref[arm] - qdot[arm])
        )
        return tau + pin.computeGeneralizedGravity(model, data, q)
