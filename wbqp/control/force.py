"""Stage 2: parallel force/position control of the fingers (paper eq. 13, docs/math.md).

Stage 1 (:mod:`wbqp.control.clik`) produces joint references ``q_d``, ``qdot_d`` and the
desired normal forces ``f_d``; stage 2 turns them into joint torques. On the joints of
finger ``i`` (the joints between its palm and its fingertip) it applies eq. 13:

``tau_i = J_i^T (k_P dp_i + f_di + k_F df_ni + k_I int df_ni) - k_d (qdot_i - qdot_di)
+ g_i(q_i)``

with ``J_i`` the positional Jacobian of fingertip ``i`` over the finger's joints,
``dp_i = p_i(q_d) - p_i(q)`` the fingertip position error between the reference and the
measured configuration, ``f_di = -f_d n_i`` the desired contact force the finger exerts on
the object (``n_i`` the object's outward normal at the contact), ``df_ni = -(f_d - f_m) n_i``
the normal force error as a vector along the normal, ``k_d`` a joint damping and ``g_i`` the
gravity torques (Pinocchio, for generality: zero for the planar robot, whose joint axes are
vertical). The integral is reset whenever the tip has no force demand (``f_d <= 0``) and is
clamped (anti-windup).

The damping acts on the velocity error (the paper writes ``- k_d qdot_i``: the same while
the reference is at rest, as in every holding phase; on the error it does not brake the
fingers when the reference moves). It damps the object held between two soft-position
fingertips; on the PyBullet plant (implicit 2 ms steps) ``k_d`` from 0.01 to 0.2 holds it
within 0.34 mm. Held explicitly over a physics step ``h``, the damping needs ``k_d h / I``
below about 1 for the lightest finger link of inertia ``I`` (at ``h = 0.25`` ms,
``k_d = 0.1`` already destabilised the planar fingers); the PyBullet plant's implicit steps
(:mod:`wbqp.plants.implicit`) take it at the step's end instead.

By default (``ForceGains.internal_integral``) the integral accumulates only the *internal*
part of the force errors of the touching tips (not in the paper). On a free object the net
wrench of the contact forces is set by the object's dynamics, not by the fingers: two
antipodal tips asked for 2 N each while a third pushes with 0.1 N measure 2.1 N and 2.0 N
whatever they do, and integrating those errors winds up opposite pushes that drag hand and
object away (measured: 10 mm in 2 s on PyBullet). With ``G`` the (6, k) wrench map of the
touching tips' normal forces (column ``i``: ``[n_i; (p_i x n_i) / s]``, ``p_i`` the fingertip
centre, through which the normal's line of action passes, ``s`` a moment scale), the
integrand is ``(I - G^+ G) df_n`` (:func:`internal_force_error`): the squeeze is integrated,
the net wrench is left to the position loop. A tip that does not touch (sensed force 0)
integrates its whole error, to find the surface again.

The arm joints (everything that is not a finger joint) run computed-torque motion control
from Pinocchio, ``tau = M_aa (k_a e + d_a edot) + g_a``, plus (by default) the feedforward
``J_a^T`` of the fingers' force terms, so that the arm does not yield under the contact
loads the fingers are asked to produce, and optionally (``ForceGains.arm_integral``) an
integral ``M_aa k_ia int e`` for the loads that feedforward leaves out (friction, weight).

With ``ForceGains.holding_integral`` a *holding* tip (a fixed contact, which grips with
friction) integrates its whole error and the internal part is taken over the other touching
tips: the friction of a hold takes the net wrench of the normal-force errors (Alex holding a
sphere under gravity: with the internal part only, the tips kept up to 0.16 N RMS of error).

On a robot with joint couplings ``q = S q_a + o`` (Alex's fingers) the law runs in the
controller's (actuated) coordinates: ``J_i`` is the chain rule ``J S`` (a coupled finger's
one column), the gravity torques ``S^T g(S q_a + o)`` and the arm's mass block that of
``S^T M S``. A finger's torque acts on its driver; the plant passes it on to the coupled
joint through the linkage (:mod:`wbqp.plants.bullet_robot`).

The controller is plain numpy/Pinocchio; a plant (``wbqp.plants.bullet``) calls it at its
own rate with the measured state, forces and contact normals.

:class:`GraspForcePlanner` chooses, each tick, the desired normal forces of the holding tips
so that with the measured forces of the other tips the net planar wrench on the object is
zero (a small ProxSuite QP with a minimum normal force).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._lapack import singular_values_and_rows
from .._validate import FloatArray, as_scalar, as_vector
from ..errors import InvalidInput
from ..model.robot import Robot
from ..model.rotations import shift_to_point

POLISH_ACTIVE = 1e-8
"""A constraint the 3-D planner's QP solution meets within this is active in its polish."""
POLISH_FEASIBLE = 1e-9
"""How far a polished solution may miss a constraint of the QP (N; N for the cones)."""
POLISH_CHANGE = 1e-6
"""How far the polish may move the 3-D planner's normal forces from ProxQP's (N)."""

BoolArray = NDArray[np.bool_]

__all__ = [
    "ForceGains",
    "FrictionGraspForcePlanner",
    "GraspForcePlanner",
    "ParallelForceController",
    "TipKinematics",
    "pad_offsets",
    "shift_to_pads",
]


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
        internal_integral: Integrate only the internal part of the touching tips' force
            errors (:func:`internal_force_error`); False: each tip its own error (eq. 13).
        holding_integral: With ``internal_integral``: a *holding* tip (a fixed active
            contact, :attr:`ParallelForceController.holding`) integrates its own whole
            error, the internal part is taken over the other touching tips only. A fixed
            contact grips with friction, which takes the net wrench of the normal-force
            errors (a friction hold under gravity: Alex's 3-D holds); sliding tips are
            frictionless and still leave it to the object's dynamics.
        arm_integral: ``k_ia``, integral gain of the arm's computed torque (1/s^3), on the
            arm joints' position errors: ``tau = M_aa (k_a e + d_a edot + k_ia int e) + g_a``
            (0: none). It removes the static yield of the arm joints under the contact loads
            the feedforward leaves out (friction, the object's weight): with ``M_aa k_a`` as
            the only stiffness, a wrist or gripper joint of small inertia yields tens of mrad
            (Alex's hand-over: the right tips 6 mm from stage 1's). Stable (Routh) for
            ``k_ia < d_a k_a``.
        arm_integral_limit: Bound on the integral's position offset ``|k_ia int e| / k_a``
            per arm joint (rad), anti-windup.
        normal_position: Fraction ``r`` of ``k_P`` along the contact normal of a tip under
            force control (``f_d > 0``): its position term is
            ``k_P (I - (1 - r) n n^T) dp`` (1: eq. 13's isotropic ``k_P``; 0: the normal
            direction under force control alone, as in hybrid force/position control). A
            stiff tangential ``k_P`` keeps a holding tip where stage 1 puts it under its
            friction load, while a soft normal one keeps the normal-force error from
            following the normal position error (``k_P`` times it, with ``r = 1``).
    """

    position: float = 200.0
    force: float = 0.5
    integral: float = 40.0
    damping: float = 0.06
    integral_limit: float = 5.0
    arm_stiffness: float = 1600.0
    arm_damping: float = 80.0
    arm_force_feedforward: bool = True
    internal_integral: bool = True
    holding_integral: bool = False
    arm_integral: float = 0.0
    arm_integral_limit: float = 0.2
    normal_position: float = 1.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if item.type in (bool, "bool"):
                if not isinstance(value, bool):
                    raise InvalidInput(f"{item.name} must be a bool, got {value!r}")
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
        self._finger_rows = np.repeat(self._finger_mask, 3, axis=0)  # per row x, y, z of a tip
        rows, cols = np.meshgrid(self.arm_joints, self.arm_joints, indexing="ij")
        self._arm_upper = (np.minimum(rows, cols), np.maximum(rows, cols))
        self._integral = [0.0] * len(self.fingertips)
        self._arm_integral = np.zeros(self.arm_joints.size)  # int e of the arm joints (rad s)
        self.holding: list[bool] = [False] * len(self.fingertips)
        """Which tips hold (fixed active contacts; set by
        :meth:`~wbqp.control.stage2.Stage2Controller.sync`), for ``holding_integral``."""
        self._ref_key = b""
        self._ref_positions = np.zeros((len(self.fingertips), 3))
        self._actuation = robot.actuation
        self._coupled = not robot.actuation.identity
        self._pad_offsets = pad_offsets(robot, self.fingertips)
        self._mass = np.zeros((robot.nv, robot.nv))  # of the last law call, symmetric
        self._lower = np.tri(robot.nv, k=-1, dtype=bool)

    def reset(self) -> None:
        """Clear the force integrators (and the arm's)."""
        self._integral = [0.0] * len(self.fingertips)
        self._arm_integral = np.zeros(self.arm_joints.size)

    @property
    def integral(self) -> FloatArray:
        """The force-error integrals ``int df_n`` (N s), one per fingertip (a copy)."""
        return np.array(self._integral)

    def kinematics(self, q: ArrayLike, qdot: ArrayLike) -> TipKinematics:
        """Fingertip positions, velocities and Jacobians at a measured state.

        Leaves the joint placements and Jacobians of the controller's Pinocchio data at ``q``
        (the next :meth:`torques` call with ``tips=`` this result reuses it); of the frames,
        only the fingertips' placements are updated.
        """
        q_arr = np.asarray(q, dtype=float)
        v_arr = np.asarray(qdot, dtype=float)
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, self._model_configuration(q_arr))
        frames = self._frame_ids
        positions = np.array([pin.updateFramePlacement(model, data, f).translation for f in frames])
        jacobians = np.array(
            [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in frames]
        )
        if self._pad_offsets:
            shift_to_pads(self._pad_offsets, data, frames, positions, jacobians)
        if self._coupled:  # the chain rule J S: torques act on the actuated coordinates
            columns = self._actuation.actuated_columns
            jacobians = np.array([columns(J) for J in jacobians])
        velocities = jacobians[:, :3, :] @ v_arr
        return TipKinematics(positions, velocities, jacobians)

    def _model_configuration(self, q: FloatArray) -> FloatArray:
        """The Pinocchio model's configuration ``S q + o`` of a controller configuration."""
        return self._actuation.model_configuration(q) if self._coupled else q

    def mass_matrix(self) -> FloatArray:
        """The mass matrix (nv, nv) of the last law evaluation, in the controller's coordinates.

        ``S^T M S`` of the model's ``M`` at the measured configuration (the coupled joints'
        inertia reaches their drivers through the coupling); ``M`` itself without couplings.
        """
        if self._coupled:
            return self._mass
        M = self._data.M  # crba fills the upper triangle
        return np.where(self._lower, M.T, M)

    def _arm_mass_and_gravity(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The arm block of the mass matrix (upper pairs) and the gravity torques at ``q``.

        Both in the controller's coordinates: ``S^T M S`` and ``S^T g`` with couplings.
        """
        model, data = self._model, self._data
        if not self._coupled:
            pin.crba(model, data, q)
            mass = data.M[self._arm_upper]  # symmetric (crba fills the upper triangle)
            return mass, pin.computeGeneralizedGravity(model, data, q)
        q_model = self._actuation.model_configuration(q)
        pin.crba(model, data, q_model)
        M = np.triu(data.M) + np.triu(data.M, 1).T
        S = self._actuation.selection
        self._mass = S.T @ M @ S
        gravity = S.T @ pin.computeGeneralizedGravity(model, data, q_model)
        return self._mass[self._arm_upper], gravity

    def reference_positions(self, q_ref: ArrayLike) -> FloatArray:
        """Fingertip positions at the reference configuration ``q_d`` (N, 3), cached."""
        q_arr = np.asarray(q_ref, dtype=float)
        key = q_arr.tobytes()
        if key != self._ref_key:
            pin.framesForwardKinematics(
                self._model, self._ref_data, self._model_configuration(q_arr)
            )
            for k, fid in enumerate(self._frame_ids):
                self._ref_positions[k] = self._ref_data.oMf[fid].translation
            for k, offset in self._pad_offsets:
                frame = self._ref_data.oMf[self._frame_ids[k]]
                self._ref_positions[k] += frame.rotation @ offset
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
        q_arr = as_vector("q", q, self.robot.nq)
        qdot_arr = as_vector("qdot", qdot, self.robot.nv)
        q_ref_arr = as_vector("q_ref", q_ref, self.robot.nq)
        qdot_ref_arr = as_vector("qdot_ref", qdot_ref, self.robot.nv)
        f_d = as_vector("desired_forces", desired_forces, n_tips)
        f_m = as_vector("measured_forces", measured_forces, n_tips)
        n = np.asarray(normals, dtype=float).reshape(n_tips, 3)
        law = self._law(q_ref_arr, qdot_ref_arr, f_d, as_scalar("dt", dt, positive=True))
        if tips is None:
            tips = self.kinematics(q_arr, qdot_arr)
        return law(q_arr, qdot_arr, f_m.tolist(), n.tolist(), tips, tips.positions.tolist())

    def _law(
        self, q_ref: FloatArray, qdot_ref: FloatArray, desired_forces: FloatArray, dt: float
    ) -> _TickLaw:
        """:meth:`torques` with fixed, validated references: the plant's per-substep path."""
        return _TickLaw(self, q_ref, qdot_ref, desired_forces, dt)


class _TickLaw:
    """Eq. 13 with one step's references: what stays fixed while the law is evaluated.

    Built by ``ParallelForceController._law`` (the PyBullet plant builds one per physics
    step, on ``q_d`` interpolated along the tick). The references, desired forces, gains and
    the fingertip positions at ``q_d`` are read once; each call evaluates the law at a
    measured state and advances the controller's integrals. The force law (per tip) and the
    arm's motion error run on Python floats (a numpy operation on N = 4 values costs as much
    as the whole law), the Jacobian and mass-matrix products on arrays: the same operations,
    in the same order, as the array formulas.
    """

    def __init__(
        self,
        controller: ParallelForceController,
        q_ref: FloatArray,
        qdot_ref: FloatArray,
        desired_forces: FloatArray,
        dt: float,
    ):
        g = controller.gains
        self._controller = controller
        self._gains = g
        self._qdot_ref = qdot_ref
        self._demand: list[float] = desired_forces.tolist()
        self._references: list[list[float]] = controller.reference_positions(q_ref).tolist()
        self._dt = dt
        self._bound = g.integral_limit / g.integral if g.integral > 0.0 else math.inf
        self._arm_bound = (
            g.arm_integral_limit * g.arm_stiffness / g.arm_integral
            if g.arm_integral > 0.0
            else math.inf
        )
        self._damping = g.damping * controller._finger_columns
        arm = controller.arm_joints  # (v index, q_d, qdot_d) of every arm joint
        self._arm_references = list(zip(arm.tolist(), q_ref[arm].tolist(), qdot_ref[arm].tolist()))

    def __call__(
        self,
        q: FloatArray,
        qdot: FloatArray,
        sensed: Sequence[float],
        normals: Sequence[Sequence[float]],
        tips: TipKinematics,
        positions: Sequence[Sequence[float]],
    ) -> FloatArray:
        """Joint torques (nv,) (N m) at a measured state, advancing the integrals.

        Args:
            q: Measured joint positions (nq,).
            qdot: Measured joint velocities (nv,).
            sensed: Sensed normal forces ``f_m``, one per fingertip.
            normals: Outward unit contact normals, one (x, y, z) per fingertip.
            tips: :meth:`ParallelForceController.kinematics` at ``(q, qdot)``.
            positions: ``tips.positions`` as nested lists.
        """
        ctrl, g = self._controller, self._gains
        demand, dt, bound = self._demand, self._dt, self._bound
        error = [d - m if d > 0.0 else 0.0 for d, m in zip(demand, sensed)]
        integrand = error
        if g.internal_integral:
            touching = [d > 0.0 and m > 0.0 for d, m in zip(demand, sensed)]
            if g.holding_integral:  # holding tips keep their whole error (not in the set)
                touching = [t and not h for t, h in zip(touching, ctrl.holding)]
            integrand = _internal_part(error, positions, normals, touching)
        integral = [
            min(max(i + x * dt, -bound), bound) if d > 0.0 else 0.0
            for d, i, x in zip(demand, ctrl._integral, integrand)
        ]
        ctrl._integral = integral
        force: list[float] = []  # k_P dp_i + f_n n_i: rows x, y, z of every tip
        normal_force: list[float] = []  # the fingers push against the outward normal
        k_p, k_f, k_i = g.position, g.force, g.integral
        reduced = g.normal_position != 1.0
        for d, e, i, (x, y, z), (x_d, y_d, z_d), (nx, ny, nz) in zip(
            demand, error, integral, positions, self._references, normals
        ):
            push = d + k_f * e + k_i * i if d > 0.0 else 0.0
            fx, fy, fz = -push * nx, -push * ny, -push * nz
            normal_force += (fx, fy, fz)
            if d > 0.0 and reduced:  # k_P (I - (1 - r) n n^T) dp
                ex, ey, ez = x_d - x, y_d - y, z_d - z
                cut = (1.0 - g.normal_position) * (ex * nx + ey * ny + ez * nz)
                ex, ey, ez = ex - cut * nx, ey - cut * ny, ez - cut * nz
                force += (k_p * ex + fx, k_p * ey + fy, k_p * ez + fz)
                continue
            force += (k_p * (x_d - x) + fx, k_p * (y_d - y) + fy, k_p * (z_d - z) + fz)
        arm = ctrl.arm_joints
        J = tips.jacobians[:, :3, :].reshape(-1, ctrl.robot.nv)  # (3N, nv), rows as in force
        tau = np.array(force) @ (J * ctrl._finger_rows)  # J_i^T (...) on finger i's joints
        tau -= self._damping * (qdot - self._qdot_ref)
        mass, gravity = ctrl._arm_mass_and_gravity(q)  # the arm block, and g
        k_a, d_a, q_list, qdot_list = g.arm_stiffness, g.arm_damping, q.tolist(), qdot.tolist()
        arm_error = [r - q_list[j] for j, r, _ in self._arm_references]
        error_arm = np.array([
            k_a * e + d_a * (r_dot - qdot_list[j])
            for e, (j, _, r_dot) in zip(arm_error, self._arm_references)
        ])  # fmt: skip
        if g.arm_integral > 0.0:  # k_ia int e, clamped to a position offset (anti-windup)
            bound = self._arm_bound
            ctrl._arm_integral = np.clip(
                ctrl._arm_integral + dt * np.array(arm_error), -bound, bound
            )
            error_arm += g.arm_integral * ctrl._arm_integral
        arm_tau = mass @ error_arm
        if g.arm_force_feedforward:
            arm_tau += np.array(normal_force) @ J[:, arm]
        tau[arm] += arm_tau
        return tau + gravity


def pad_offsets(robot: Robot, fingertips: Sequence[str]) -> list[tuple[int, FloatArray]]:
    """``(k, p_pad)`` of each fingertip ``k`` whose pad frame is offset from it.

    The pad frames of the robot's profile (:meth:`~wbqp.model.profile.RobotProfile.pad_frame`,
    as the grasp's contacts use them, :mod:`wbqp.model.grasp`); none without a profile.
    """
    profile = getattr(robot, "profile", None)
    if profile is None:
        return []
    out = []
    for k, tip in enumerate(fingertips):
        if tip in profile.fingertips:
            offset = np.array(profile.pad_frame(tip).offset, dtype=float)
            if offset.any():
                out.append((k, offset))
    return out


def shift_to_pads(
    offsets: Sequence[tuple[int, FloatArray]],
    data: Any,
    frames: Sequence[int],
    positions: FloatArray,
    jacobians: FloatArray,
) -> None:
    """Move fingertip positions and twist Jacobians to the pad frames' origins (in place).

    ``o_P = o_F + R_F p_pad`` and ``J_P = [[I, -S(R_F p_pad)], [0, I]] J_F`` (the grasp's pad
    frames, :mod:`wbqp.model.grasp`), with ``R_F`` from ``data.oMf`` (placements updated).
    """
    for k, offset in offsets:
        lever = data.oMf[frames[k]].rotation @ offset
        positions[k] += lever
        shift_to_point(jacobians[k], lever)


def internal_force_error(
    error: FloatArray,
    positions: FloatArray,
    normals: FloatArray,
    touching: np.ndarray,
    moment_scale: float = 0.05,
    rank_tolerance: float = 1e-9,
) -> FloatArray:
    """The part of the touching tips' normal-force errors that loads no net object wrench.

    With ``G`` (6, k) over the touching tips, column ``i`` = ``[n_i; (p_i x n_i) / s]`` (the
    wrench of a unit normal force along ``n_i`` whose line passes through ``p_i``), returns
    ``error`` with its touching entries replaced by ``(I - G^+ G) e`` (the projection onto
    the null space of ``G``, from its SVD; singular values below ``rank_tolerance`` times the
    largest count as zero). Other entries are returned unchanged.

    Args:
        error: Normal-force errors (N,) (N).
        positions: Points on each force's line of action, e.g. the fingertip centres (N, 3).
        normals: Unit contact normals (N, 3).
        touching: Which tips take part (N,) bool.
        moment_scale: ``s`` (m), makes the moment rows O(1) for the rank decision.
        rank_tolerance: Relative singular-value threshold.
    """
    out = np.array(error, dtype=float)
    out[:] = _internal_part(
        out.tolist(),
        np.asarray(positions, dtype=float).tolist(),
        np.asarray(normals, dtype=float).tolist(),
        np.asarray(touching, dtype=bool).tolist(),
        moment_scale,
        rank_tolerance,
    )
    return out


def _internal_part(
    error: list[float],
    positions: Sequence[Sequence[float]],
    normals: Sequence[Sequence[float]],
    touching: list[bool],
    moment_scale: float = 0.05,
    rank_tolerance: float = 1e-9,
) -> list[float]:
    """:func:`internal_force_error` on lists (N tips; the SVD is the only array operation)."""
    index = [k for k, t in enumerate(touching) if t]
    if not index:
        return list(error)
    s = moment_scale
    rows: list[float] = []  # G^T (k, 6), row-major
    for k in index:
        (p0, p1, p2), (n0, n1, n2) = positions[k], normals[k]
        rows += (n0, n1, n2, (p1 * n2 - p2 * n1) / s, (p2 * n0 - p0 * n2) / s,
                 (p0 * n1 - p1 * n0) / s)  # fmt: skip
    sigma, Vt = singular_values_and_rows(np.array(rows).reshape(-1, 6).T)
    values = sigma.tolist()
    threshold = rank_tolerance * values[0]
    rank = len([v for v in values if v > threshold]) if values[0] > 0 else 0
    null = Vt.tolist()[rank:]  # orthonormal rows spanning null(G)
    e = [error[k] for k in index]
    weights = [sum([v * x for v, x in zip(row, e)], 0.0) for row in null]
    out = list(error)
    for j, k in enumerate(index):
        out[k] = sum([w * row[j] for w, row in zip(weights, null)], 0.0)
    return out


def _planned_tips(
    nominal: ArrayLike, measured: ArrayLike, holding: ArrayLike, active: ArrayLike | None
) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray, BoolArray]:
    """A planner's inputs checked: ``(f_nom, f_meas, holding, touching, other touching)``.

    The holding tips are those asked for that touch (``active``, default all).
    """
    f_nom = as_vector("nominal", nominal)
    size = f_nom.size
    f_meas = as_vector("measured", measured, size)
    on = np.ones(size, dtype=bool) if active is None else np.asarray(active, bool).reshape(size)
    hold = np.asarray(holding, dtype=bool).reshape(size) & on
    return f_nom, f_meas, hold, on, on & ~hold


def _force_bounds(
    target: FloatArray, min_force: float, max_change: float
) -> tuple[FloatArray, FloatArray]:
    """The planned forces' box: within ``max_change`` of ``target``, at least ``min_force``.

    The upper bound is capped at 1e20: ProxQP needs finite bounds.
    """
    lower = np.maximum(min_force, target - max_change)
    return lower, np.minimum(np.maximum(target + max_change, lower), 1e20)


class GraspForcePlanner:
    """Desired normal forces of the holding tips for zero net planar wrench on the object.

    The force a tip exerts on the object is ``-f_i n_i`` (``n_i`` the outward normal) at
    the contact point ``p_i``. In the object frame (origin ``o``, yaw ``psi``) its planar
    wrench is ``w_i f_i`` with ``w_i = -(n_x, n_y, (r_x n_y - r_y n_x) / s)``,
    ``r = R^T (p_i - o)`` and ``s`` the moment scale (rows fx, fy, mz / s: all O(1)). With
    ``W_h`` the columns of the holding tips and ``w_o = sum w_j f_j`` over the measured
    forces of the other tips, each call solves

    ``min_f |W_h f + w_o|^2 + lambda |f - f_nominal|^2``
    ``s.t.   l <= f <= max(l, f_nominal + delta)``,  ``l = max(f_min, f_nominal - delta)``

    with ProxSuite's dense ProxQP (box constraints): one QP object, rebuilt only when the
    number of holding tips changes, warm-started from the previous solution. Then
    ``refinements`` proximal passes solve it again with ``f_nominal`` replaced by the last
    solution: the wrench that ``lambda`` leaves shrinks by ``lambda / sigma^2`` per pass
    while the component of ``f`` that does not change the wrench (the squeeze of antipodal
    tips) stays the nominal one. When some ``f`` within the bounds zeroes the net wrench the
    result does so (to ~1e-9), nearest the nominal forces.
    Otherwise the result is the least-squares wrench within the bounds (e.g. a force along
    the object's x that tips with normals along y cannot balance: friction must). The trust
    region ``delta`` keeps that case near the nominal forces: two nearly antipodal tips
    balance a small stray moment only with a large squeeze (unbounded, the exchange's start,
    tip 4 touching with 5.8 N, asked 72 N, and on PyBullet that loop lost the object).

    Args:
        min_force: ``f_min`` (N), lower bound of every holding tip's normal force.
        regularization: ``lambda`` (dimensionless, on the wrench rows' scale).
        moment_scale: ``s`` (m), scale of the moment row.
        refinements: Proximal passes after the first solve.
        max_change: ``delta`` (N), largest change of a holding tip's force from its
            nominal one, ``> 0`` (``math.inf``: no trust region).

    Raises:
        InvalidInput: for a negative or non-finite parameter, or a non-positive scale or
            ``max_change``.
    """

    def __init__(
        self,
        min_force: float = 0.1,
        regularization: float = 1e-6,
        moment_scale: float = 0.05,
        refinements: int = 1,
        *,
        max_change: float = 0.5,
    ):
        self.min_force = as_scalar("min_force", min_force, nonnegative=True)
        number = isinstance(max_change, int | float) and not isinstance(max_change, bool)
        if not (number and max_change > 0.0):  # inf: unbounded
            raise InvalidInput(f"max_change must be a number > 0 (inf: none), got {max_change!r}")
        self.max_change = float(max_change)
        self.regularization = as_scalar("regularization", regularization, positive=True)
        self.moment_scale = as_scalar("moment_scale", moment_scale, positive=True)
        if isinstance(refinements, bool) or not isinstance(refinements, int) or refinements < 0:
            raise InvalidInput(f"refinements must be an int >= 0, got {refinements!r}")
        self.refinements = refinements
        self._qp: Any = None
        self._n = -1
        self.iterations = 0
        """ProxQP iterations of the last :meth:`plan` (all passes)."""

    def wrench_matrix(
        self,
        points: ArrayLike,
        normals: ArrayLike,
        object_position: ArrayLike = (0.0, 0.0, 0.0),
        object_yaw: float = 0.0,
    ) -> FloatArray:
        """``W`` (3, N): the object-frame planar wrench (fx, fy, mz / s) per newton of each tip."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        n = np.asarray(normals, dtype=float).reshape(-1, 3)
        o = as_vector("object_position", object_position, 3)
        c, s = np.cos(float(object_yaw)), np.sin(float(object_yaw))
        R2 = np.array([[c, -s], [s, c]])
        r = (p[:, :2] - o[:2]) @ R2  # R^T (p - o), row-wise
        nl = n[:, :2] @ R2
        moment = (r[:, 0] * nl[:, 1] - r[:, 1] * nl[:, 0]) / self.moment_scale
        return -np.vstack([nl[:, 0], nl[:, 1], moment])

    def net_wrench(
        self,
        points: ArrayLike,
        normals: ArrayLike,
        forces: ArrayLike,
        object_position: ArrayLike = (0.0, 0.0, 0.0),
        object_yaw: float = 0.0,
    ) -> FloatArray:
        """Net planar wrench (fx, fy, mz / s) of normal forces on the object (object frame)."""
        W = self.wrench_matrix(points, normals, object_position, object_yaw)
        return W @ np.asarray(forces, dtype=float).reshape(W.shape[1])

    def plan(
        self,
        points: ArrayLike,
        normals: ArrayLike,
        measured: ArrayLike,
        nominal: ArrayLike,
        holding: ArrayLike,
        active: ArrayLike | None = None,
        object_position: ArrayLike = (0.0, 0.0, 0.0),
        object_yaw: float = 0.0,
    ) -> FloatArray:
        """Desired normal forces (N,): the holding tips' from the QP, the others' nominal.

        Args:
            points: Contact points (N, 3), world frame (m); ignored where not active.
            normals: Outward unit normals of the object there (N, 3).
            measured: Measured normal forces (N,) (N), used for the non-holding tips.
            nominal: Nominal desired forces (N,) (N): the regularisation target of the
                holding tips, passed through for the others.
            holding: Which tips' forces are chosen (N,) bool.
            active: Which tips touch (default all); inactive ones contribute nothing.
            object_position: Object position (3,) (m): the origin of the wrench's frame.
            object_yaw: Object yaw (rad): the orientation of the wrench's frame.

        Returns:
            The desired forces; the nominal ones unchanged when no tip is holding.

        Raises:
            InvalidInput: for inconsistent shapes or non-finite values.
        """
        f_nom, f_meas, hold, on, others = _planned_tips(nominal, measured, holding, active)
        size = f_nom.size
        out = f_nom.copy()
        k = int(hold.sum())
        if k == 0:
            return out
        p = np.asarray(points, dtype=float).reshape(size, 3)
        n = np.asarray(normals, dtype=float).reshape(size, 3)
        if not (np.isfinite(p[on]).all() and np.isfinite(n[on]).all()):
            raise InvalidInput("contact points and normals of active tips must be finite")
        W = self.wrench_matrix(np.where(on[:, None], p, 0.0), np.where(on[:, None], n, 0.0),
                               object_position, object_yaw)  # fmt: skip
        W_h = W[:, hold]
        w_o = W[:, others] @ f_meas[others]
        lam = self.regularization
        H = 2.0 * (W_h.T @ W_h + lam * np.eye(k))
        target = f_nom[hold]
        lower, upper = _force_bounds(target, self.min_force, self.max_change)
        iterations = 0
        for _ in range(1 + self.refinements):
            x = self._solve(H, 2.0 * (W_h.T @ w_o - lam * target), lower, upper)
            iterations += int(self._qp.results.info.iter)
            target = x  # proximal pass: the wrench left by lambda shrinks by lambda / sigma^2
        self.iterations = iterations
        out[hold] = np.clip(x, lower, upper)  # the solver's round-off
        return out

    def _solve(
        self, H: FloatArray, g: FloatArray, lower: FloatArray, upper: FloatArray
    ) -> FloatArray:
        from proxsuite import proxqp

        k = g.size
        if self._qp is None or self._n != k:
            qp = proxqp.dense.QP(k, 0, 0, True)  # box constraints only
            qp.settings.eps_abs = 1e-12
            qp.settings.eps_rel = 0.0
            qp.settings.verbose = False
            none, empty = np.zeros((0, k)), np.zeros(0)
            qp.init(H, g, none, empty, none, empty, empty, lower, upper)
            qp.solve()
            # warm start from the next solve on (asking for it before the first one crashes)
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._qp, self._n = qp, k
        else:
            self._qp.update(H=H, g=g, l_box=lower, u_box=upper)
            self._qp.solve()
        x = np.asarray(self._qp.results.x, dtype=float).copy()
        if not np.isfinite(x).all():  # pragma: no cover - ProxQP on a convex box QP
            raise InvalidInput("the grasp force planner produced a non-finite solution")
        return x


def _polish(
    H: FloatArray,
    g: FloatArray,
    A: FloatArray,
    b: FloatArray,
    C: FloatArray,
    c_upper: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    x: FloatArray,
    k: int,
) -> FloatArray | None:
    """A QP's solution ``x`` solved again in closed form on its active set (None: refused).

    The QP is ``min 1/2 y^T H y + g^T y`` s.t. ``A y = b``, ``C y <= c_upper``,
    ``lower <= y <= upper``, with a unique optimum. The constraints ``x`` meets within
    ``POLISH_ACTIVE`` are taken as equalities, ``E y = e``, and the KKT system
    ``[H E^T; E 0] [y; lambda] = [-g; e]`` is solved (LU; by least squares where it is
    singular or LU does not solve it to round-off). On the optimum's
    active set its solution is the optimum itself, a function of the QP's data and the
    active set alone: it does not carry the solver's last bits. It is refused (None) unless
    the KKT system is solved to 1e-9 of its right-hand side's largest entry (plus 1e-9),
    every constraint holds within ``POLISH_FEASIBLE`` (the check that refuses a wrong
    active set), and the first ``k`` entries (the planner's normal forces, the
    well-conditioned part of ``y``) are within ``POLISH_CHANGE`` of ``x``'s. The active set
    is read from distances alone (no multiplier signs): a constraint weakly active at ``x``
    can make the polish infeasible, and then ``x`` itself is returned.
    """
    n = x.size
    at_lower = x <= lower + POLISH_ACTIVE
    at_upper = x >= upper - POLISH_ACTIVE
    cones = C @ x >= c_upper - POLISH_ACTIVE
    eye = np.eye(n)
    E = np.vstack([A, C[cones], eye[at_lower], eye[at_upper]])
    e = np.concatenate([b, c_upper[cones], lower[at_lower], upper[at_upper]])
    m = e.size
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = H
    kkt[:n, n:] = E.T
    kkt[n:, :n] = E
    rhs = np.concatenate([-g, e])
    tolerance = 1e-9 * (1.0 + float(np.abs(rhs).max()))

    def solves(z: FloatArray) -> bool:
        return bool(np.isfinite(z).all()) and float(np.abs(kkt @ z - rhs).max()) <= tolerance

    try:
        solution = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:  # singular (a redundant active row): least squares
        solution = np.full(n + m, math.nan)
    if not solves(solution):
        solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    solved = solves(solution)
    y = solution[:n]
    feasible = (
        np.abs(A @ y - b).max() <= POLISH_FEASIBLE
        and (C @ y - c_upper).max(initial=0.0) <= POLISH_FEASIBLE
        and (lower - y).max() <= POLISH_FEASIBLE
        and (y - upper).max() <= POLISH_FEASIBLE
    )
    near = np.abs(y[:k] - x[:k]).max(initial=0.0) <= POLISH_CHANGE
    return y if solved and feasible and near else None


class FrictionGraspForcePlanner:
    """Desired normal forces of the holding tips for a 3-D equilibrium inside friction cones.

    Tip ``i`` exerts on the object, at its contact point ``p_i`` (world frame), the force
    ``F_i = -f_i n_i + t_i1 u_i + t_i2 v_i``: ``n_i`` the object's outward unit normal,
    ``(u_i, v_i)`` an orthonormal tangent basis (``v_i = n_i x u_i``), ``f_i`` the normal
    force and ``t_i`` the friction. Its wrench about the object's centre of mass ``c``,
    moment rows divided by the scale ``s``, is ``[F_i; (p_i - c) x F_i / s]``. With
    ``W_f`` (6, k) and ``W_t`` (6, 2k) the columns of the ``k`` holding tips' normal and
    tangential components, ``w_o`` the wrench of the other touching tips' measured normal
    forces (frictionless: sliding contacts) and ``w_g = [m g; 0]`` the object's weight, each
    call solves the QP in ``x = (f, t, s^+, s^-)``:

    ``min  |f - f_nominal|^2 + epsilon |t|^2 + rho 1^T (s^+ + s^-)``

    ``s.t. W_f f + W_t t - s^+ + s^- = -(w_o + w_g)``        (object equilibrium)

    ``     d_j^T t_i <= mu cos(pi / m) f_i,  j = 1..m``        (linearised friction cones)

    ``     l <= f <= u,  s^+, s^- >= 0``

    with ``d_j = (cos(2 pi j / m), sin(2 pi j / m))``: the ``m``-facet pyramid inscribed in
    the cone ``|t_i| <= mu f_i`` (conservative: a point inside it is inside the cone),
    ``l = max(f_min, f_nominal - delta)``, ``u = max(l, f_nominal + delta)`` (the trust
    region ``delta``, as in :class:`GraspForcePlanner`). The small ``epsilon`` makes the
    optimum unique: without it the friction of three or more tips is not (an internal
    tangential squeeze costs nothing). It trades normal force against friction at a rate
    ``epsilon``: about 1e-8 N of normal force at the default. The slacks ``s^+ - s^-`` make the
    equilibrium an exact L1 penalty: whenever some forces within the bounds and the cones
    balance the object and the equality's multipliers are below ``rho``, the result does so
    (to the solver's tolerance) and is the one nearest the nominal normal forces; otherwise it
    is the least L1 wrench residual (e.g. one holding tip cannot hold a weight off its
    normal's line, or the cones are too narrow). Only the normal forces are returned (stage
    2 controls normal forces: eq. 13's ``f_di``); the friction ``t`` is a variable of the
    QP, left to the contacts. Nominal forces that already balance with friction inside the
    cones come back unchanged but for that trade. Quasi-static: the object's
    acceleration is left out.

    The QP is solved with ProxSuite's dense ProxQP (one QP object, rebuilt only when the
    number of holding tips changes, warm-started from the previous solution; box
    constraints on ``f`` and the slacks, inequality rows for the cones). A solve that does
    not reach ``SOLVED`` is retried cold, then cold without the tie-break (ProxQP 0.8 calls
    some of these always-feasible QPs infeasible with the tie-break's weak curvature: the
    friction may then not be unique, the polish may be refused and ProxQP's own answer is
    returned, :attr:`polished` false); if that fails too, the nominal forces are returned
    (and :attr:`status` says so). A solved QP is then polished: solved again in closed form
    on the constraints ProxQP's solution meets (:func:`_polish`), so that the result does not
    carry ProxQP's last bits, which differ from process to process (:attr:`polished`).

    Args:
        friction: ``mu``, the cones' Coulomb coefficient (``> 0``): plan with a margin below
            the pads' real one, so that friction the plan needs is there to spare.
        mass: Object mass ``m`` (kg, ``>= 0``).
        gravity: Gravity ``g`` (3,) (m/s^2), world frame.
        facets: ``m``, the number of facets of each cone (an int ``>= 3``).
        min_force: ``f_min`` (N), lower bound of every holding tip's normal force.
        max_change: ``delta`` (N), largest change from the nominal force, ``> 0``
            (``math.inf``: none).
        moment_scale: ``s`` (m), scale of the moment rows.
        penalty: ``rho``, weight of the L1 equilibrium residual (``> 0``; in N per N of
            residual).
        friction_weight: ``epsilon``, weight of the friction's tie-break (``> 0``).

    Raises:
        InvalidInput: for a parameter out of its range (named with the value).
    """

    def __init__(
        self,
        friction: float,
        mass: float,
        gravity: ArrayLike = (0.0, 0.0, -9.81),
        *,
        facets: int = 8,
        min_force: float = 0.1,
        max_change: float = math.inf,
        moment_scale: float = 0.05,
        penalty: float = 1e3,
        friction_weight: float = 1e-8,
    ):
        self.friction = as_scalar("friction", friction, positive=True)
        self.mass = as_scalar("mass", mass, nonnegative=True)
        self.gravity = as_vector("gravity", gravity, 3).copy()
        if isinstance(facets, bool) or not isinstance(facets, int) or facets < 3:
            raise InvalidInput(f"facets must be an int >= 3, got {facets!r}")
        self.facets = facets
        self.min_force = as_scalar("min_force", min_force, nonnegative=True)
        number = isinstance(max_change, int | float) and not isinstance(max_change, bool)
        if not (number and max_change > 0.0):  # inf: unbounded
            raise InvalidInput(f"max_change must be a number > 0 (inf: none), got {max_change!r}")
        self.max_change = float(max_change)
        self.moment_scale = as_scalar("moment_scale", moment_scale, positive=True)
        self.penalty = as_scalar("penalty", penalty, positive=True)
        self.friction_weight = as_scalar("friction_weight", friction_weight, positive=True)
        angles = 2.0 * np.pi * np.arange(facets) / facets
        self._directions = np.column_stack([np.cos(angles), np.sin(angles)])  # (m, 2)
        self._inscribed = math.cos(math.pi / facets)
        self._qp: Any = None
        self._n = -1
        self.iterations = 0
        """ProxQP iterations of the last :meth:`plan` (0: no QP was solved)."""
        self.status = "none"
        """The last :meth:`plan`: ``"none"`` (no holding tip), ``"solved"``, ``"retried"``
        (solved cold after a failed warm start, or without the friction's tie-break after
        that failed too) or ``"failed"`` (nominal forces returned)."""
        self.residual = np.zeros(6)
        """The equilibrium residual ``W x + w_o + w_g`` of the last solve (N; moments / s)."""
        self.tangential = np.zeros((0, 2))
        """The QP's friction ``t`` (k, 2) of the last solve, in each tip's :meth:`tangent_basis`."""
        self.polished = False
        """Whether the last solve's result is the closed-form polish on its active set
        (:func:`_polish`) rather than ProxQP's own iterate."""

    @staticmethod
    def tangent_basis(normals: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(u, v)`` (N, 3) each: orthonormal tangents with ``v = n x u``.

        ``u`` is the unit projection on the tangent plane of the world axis least aligned with
        ``n`` (the first of x, y, z on ties): a deterministic, well-conditioned basis.
        """
        n = np.asarray(normals, dtype=float).reshape(-1, 3)
        axes = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        u = axes - np.sum(axes * n, axis=1, keepdims=True) * n
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return u, np.cross(n, u)

    def wrench_matrix(
        self, points: ArrayLike, normals: ArrayLike, center: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """``(W_f, W_t)``: the wrenches (6, N) and (6, 2N) per newton of normal and friction.

        Column ``i`` of ``W_f``: ``[-n_i; (p_i - c) x (-n_i) / s]``; columns ``2i, 2i+1`` of
        ``W_t``: the same of ``u_i`` and ``v_i`` (world frame, about ``c``).
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        n = np.asarray(normals, dtype=float).reshape(-1, 3)
        r = p - as_vector("center", center, 3)
        u, v = self.tangent_basis(n)
        s = self.moment_scale

        def columns(d: FloatArray) -> FloatArray:
            return np.vstack([d.T, np.cross(r, d).T / s])

        W_t = np.empty((6, 2 * p.shape[0]))
        W_t[:, 0::2], W_t[:, 1::2] = columns(u), columns(v)
        return columns(-n), W_t

    def weight_wrench(self) -> FloatArray:
        """``w_g = [m g; 0]``: the weight's wrench about the centre of mass."""
        return np.concatenate([self.mass * self.gravity, np.zeros(3)])

    def plan(
        self,
        points: ArrayLike,
        normals: ArrayLike,
        measured: ArrayLike,
        nominal: ArrayLike,
        holding: ArrayLike,
        active: ArrayLike | None = None,
        center: ArrayLike = (0.0, 0.0, 0.0),
    ) -> FloatArray:
        """Desired normal forces (N,): the holding tips' from the QP, the others' nominal.

        Args:
            points: Contact points (N, 3), world frame (m); ignored where not active.
            normals: Outward unit normals of the object there (N, 3).
            measured: Measured normal forces (N,) (N), used for the non-holding touching tips.
            nominal: Nominal desired forces (N,) (N): the holding tips' targets, passed
                through for the others.
            holding: Which tips' forces are chosen (N,) bool.
            active: Which tips touch (default all); inactive ones contribute nothing.
            center: The object's centre of mass (3,) (m), where its weight acts.

        Returns:
            The desired forces; the nominal ones unchanged when no tip is holding.

        Raises:
            InvalidInput: for inconsistent shapes, non-finite values, or a normal that is
                not a unit vector.
        """
        f_nom, f_meas, hold, on, others = _planned_tips(nominal, measured, holding, active)
        size = f_nom.size
        out = f_nom.copy()
        k = int(hold.sum())
        self.iterations = 0
        self.polished = False
        if k == 0:
            self.status = "none"
            return out
        p = np.asarray(points, dtype=float)
        n = np.asarray(normals, dtype=float)
        if p.shape != (size, 3) or n.shape != (size, 3):
            raise InvalidInput(
                f"points and normals must have shape ({size}, 3), got {p.shape} and {n.shape}"
            )
        p, n = p[on], n[on]
        if not (np.isfinite(p).all() and np.isfinite(n).all()):
            raise InvalidInput("contact points and normals of active tips must be finite")
        lengths = np.linalg.norm(n, axis=1)
        if np.abs(lengths - 1.0).max() > 1e-6:
            raise InvalidInput(f"normals must be unit vectors, got lengths {lengths.tolist()}")
        W_f, W_t = self.wrench_matrix(p, n, center)
        held = hold[on]
        rest = others[on]
        tangential = np.repeat(held, 2)
        target = f_nom[hold]
        bias = W_f[:, rest] @ f_meas[others] + self.weight_wrench()  # w_o + w_g
        bounds = _force_bounds(target, self.min_force, self.max_change)
        x, ok = self._solve(W_f[:, held], W_t[:, tangential], bias, target, bounds)
        if not ok:
            self.status = "failed"
            return out
        f = np.clip(x[:k], *bounds)
        self.tangential = x[k : 3 * k].reshape(k, 2)
        self.residual = W_f[:, held] @ x[:k] + W_t[:, tangential] @ x[k : 3 * k] + bias
        out[hold] = f
        return out

    def _solve(
        self,
        W_f: FloatArray,
        W_t: FloatArray,
        bias: FloatArray,
        target: FloatArray,
        bounds: tuple[FloatArray, FloatArray],
    ) -> tuple[FloatArray, bool]:
        """The QP of the class, warm-started (``bounds``: the normal forces'); ``(x, solved)``."""
        from proxsuite import proxqp

        k = target.size
        n_var = 3 * k + 12
        m = self.facets
        H = np.zeros((n_var, n_var))
        H[:k, :k] = 2.0 * np.eye(k)
        H[k : 3 * k, k : 3 * k] = 2.0 * self.friction_weight * np.eye(2 * k)
        g = np.zeros(n_var)
        g[:k] = -2.0 * target
        g[3 * k :] = self.penalty
        A = np.hstack([W_f, W_t, -np.eye(6), np.eye(6)])
        b = -bias
        C = np.zeros((m * k, n_var))  # d_j^T t_i - mu cos(pi / m) f_i <= 0
        for i in range(k):
            C[i * m : (i + 1) * m, i] = -self.friction * self._inscribed
            C[i * m : (i + 1) * m, k + 2 * i : k + 2 * i + 2] = self._directions
        c_lower, c_upper = np.full(m * k, -1e20), np.zeros(m * k)
        f_lower, f_upper = bounds
        big = np.full(2 * k, 1e20)  # ProxQP: finite bounds; the friction is free
        lower = np.concatenate([f_lower, -big, np.zeros(12)])
        upper = np.concatenate([f_upper, big, np.full(12, 1e20)])
        solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        if self._qp is None or self._n != k:
            self._qp, self._n = None, k
            qp = self._new_qp(n_var, m * k, H, g, A, b, C, c_lower, c_upper, lower, upper)
            self._qp = qp
        else:
            qp = self._qp
            qp.update(H=H, g=g, A=A, b=b, C=C, l=c_lower, u=c_upper, l_box=lower, u_box=upper)
            qp.solve()
            self.status = "solved"
            if qp.results.info.status != solved:  # ProxQP 0.8 on degenerate QPs: retry cold
                self.iterations += int(qp.results.info.iter)
                qp = self._new_qp(n_var, m * k, H, g, A, b, C, c_lower, c_upper, lower, upper)
                self._qp = qp
                self.status = "retried"
        self.iterations += int(qp.results.info.iter)
        x = np.asarray(qp.results.x, dtype=float).copy()
        ok = qp.results.info.status == solved and bool(np.isfinite(x).all())
        if not ok:  # ProxQP 0.8 can call the tie-break's weak curvature infeasible: without it
            self._qp = None  # start cold next time
            H[k : 3 * k, k : 3 * k] = 0.0
            fallback = self._new_qp(n_var, m * k, H, g, A, b, C, c_lower, c_upper, lower, upper)
            self.iterations += int(fallback.results.info.iter)
            x = np.asarray(fallback.results.x, dtype=float).copy()
            ok = fallback.results.info.status == solved and bool(np.isfinite(x).all())
            self.status = "retried"
            if not ok:
                return x, ok
        polished = _polish(H, g, A, b, C, c_upper, lower, upper, x, k)
        self.polished = polished is not None
        return (x if polished is None else polished), ok

    def _new_qp(self, n_var: int, n_in: int, *data: Any) -> Any:
        """A ProxQP dense QP with box constraints, initialised and solved cold."""
        from proxsuite import proxqp

        qp = proxqp.dense.QP(n_var, 6, n_in, True)
        qp.settings.eps_abs = 1e-10
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.init(*data)
        qp.solve()
        # warm start from the next solve on (asking for it before the first one crashes)
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self.status = "solved"
        return qp
