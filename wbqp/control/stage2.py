"""Stage 2 as a controller: sensed joints and forces in, joint torques out (paper eq. 13).

:class:`Stage2Controller` runs at the torque loop's rate (the physics rate in simulation,
500 Hz - 1 kHz on a robot) between stage-1 ticks. Each tick it takes stage 1's
:class:`~wbqp.control.clik.Command` (:meth:`Stage2Controller.command`: ``q_d``, ``qdot_d``,
``f_d``; the :class:`~wbqp.control.force.GraspForcePlanner`, when given, replaces the
holding tips' ``f_d``), then each step :meth:`Stage2Controller.torques` turns the sensed
joint state and normal forces into torques with
:class:`~wbqp.control.force.ParallelForceController` (eq. 13), on ``q_d`` interpolated
along the tick from the last command's to this one's (as stage 1's Euler step moves).
A missing reading (NaN) switches that tip's force feedback off for the step (its desired
force stands for the reading).

For a simulator that integrates the torques linearly implicitly
(:mod:`wbqp.plants.implicit`), :meth:`Stage2Controller.derivatives` gives the law's own
``dtau/dq`` and ``dtau/dv`` at the last step (fingertip stiffness, finger damping, the arm's
computed torque) and ``dtau/df_m``, its sensitivity to the sensed forces (the ``k_F``
feedback); the plant closes the chain through its own contact model (``df_m/dq``).

:func:`run_tick` is the simulation's call pattern for one stage-1 tick on a plant with
``sense()`` and ``step()`` (:class:`~wbqp.plants.BulletPlant`); on a robot the same
:meth:`~Stage2Controller.torques` calls run from its sensors (``examples/stage2_robot_loop.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike

from .._validate import FloatArray, as_scalar, as_vector
from ..errors import InvalidInput
from ..model.robot import Robot
from .force import (
    ForceGains,
    FrictionGraspForcePlanner,
    GraspForcePlanner,
    ParallelForceController,
    TipKinematics,
)

__all__ = ["Reading", "Stage2Controller", "run_tick"]


class Reading(NamedTuple):
    """What a torque loop's sensors give stage 2 at one instant (world frame, SI units).

    Attributes:
        time: Sensing time (s).
        q: Joint positions (nq,) (rad).
        qdot: Joint velocities (nv,) (rad/s).
        forces: Sensed normal forces, one per fingertip (N); NaN: no reading.
        normals: Outward unit normals of the object at the contacts, one (x, y, z) per tip.
        points: Contact points, one (x, y, z) per tip (m) (for the grasp force planner).
        touching: Whether each tip touches (for the planner).
        object_position: Object position (3,) (m) (for the planner).
        object_yaw: Object yaw (rad) (for the planner).
        object_rotation: Object orientation (3, 3), world frame (None: a planar plant's,
            the rotation about z by ``object_yaw``).
    """

    time: float
    q: FloatArray
    qdot: FloatArray
    forces: list[float]
    normals: Sequence[Sequence[float]]
    points: Sequence[Sequence[float]]
    touching: Sequence[bool]
    object_position: FloatArray
    object_yaw: float
    object_rotation: FloatArray | None = None


class References(Protocol):
    """What stage 2 reads from a stage-1 command (:class:`~wbqp.control.clik.Command`)."""

    @property
    def q(self) -> FloatArray:
        """Joint position references ``q_d`` (nq,)."""

    @property
    def qdot(self) -> FloatArray:
        """Joint velocity references ``qdot_d`` (nv,)."""

    @property
    def forces(self) -> FloatArray:
        """Desired normal forces ``f_d`` (N,)."""


class TorquePlant(Protocol):
    """A plant stage 2 drives (:class:`~wbqp.plants.BulletPlant`)."""

    @property
    def substeps(self) -> int:
        """Physics steps per stage-1 tick."""

    @property
    def time_step(self) -> float:
        """Physics step (s)."""

    @property
    def needs_derivatives(self) -> bool:
        """Whether :meth:`step` uses the torque law's derivatives."""

    @property
    def reading(self) -> Reading:
        """The last :meth:`sense` result."""

    def sense(self) -> Reading:
        """Read the sensors at the current state."""

    def step(
        self,
        tau: FloatArray,
        dtau_dq: FloatArray | None = None,
        dtau_dv: FloatArray | None = None,
        dtau_dforce: FloatArray | None = None,
    ) -> None:
        """Apply the motor torques for one physics step."""


class Stage2Controller:
    """Stage 2 (eq. 13) as a torque-loop controller, see the module.

    Args:
        robot: The robot model stage 2 uses.
        gains: Stage-2 gains (default :class:`~wbqp.control.force.ForceGains`).
        fingertips: Fingertip frames, in the order of the force vectors (default the
            robot's).
        period: The torque loop's period ``h`` (s), for the force integral.
        grasp_force_planner: If given, each tick the desired forces of the holding tips
            (fixed active contacts, :meth:`sync`) come from it: zero net wrench on the
            object with the sensed forces of the other tips.

    Raises:
        InvalidInput: for a period that is not a finite number > 0.
    """

    def __init__(
        self,
        robot: Robot,
        gains: ForceGains | None = None,
        fingertips: Sequence[str] | None = None,
        *,
        period: float,
        grasp_force_planner: GraspForcePlanner | FrictionGraspForcePlanner | None = None,
    ):
        self.force = ParallelForceController(robot, gains, fingertips)
        """The eq. 13 law (its gains, integrals and finger/arm joints)."""
        self.period = as_scalar("period", period, positive=True)
        self.planner = grasp_force_planner
        n_tips = len(self.force.fingertips)
        nv = robot.nv
        self._holding = np.zeros(n_tips, dtype=bool)
        self.planned_forces = np.zeros(n_tips)
        """The desired forces of the current tick (the planner's, else the command's)."""
        self._desired: FloatArray | None = None
        self._last_q_ref: FloatArray | None = None
        self._start = self._q_ref = self._qdot_ref = np.zeros(0)
        self._steps = self._step = 0
        self._tips: TipKinematics | None = None
        self._normals: Sequence[Sequence[float]] = ()
        self._arm_columns = np.zeros(nv)
        self._arm_columns[self.force.arm_joints] = 1.0
        self._arm_pairs = np.outer(self._arm_columns, self._arm_columns)
        self._gains: object = None  # the gains the next two were made from
        self._push_masks = self._finger_damping = np.zeros(0)
        self.time = math.nan
        """Time of the last :meth:`torques` step (s)."""

    @property
    def gains(self) -> ForceGains:
        """The stage-2 gains (may be replaced)."""
        return self.force.gains

    @gains.setter
    def gains(self, value: ForceGains) -> None:
        self.force.gains = value

    @property
    def fingertips(self) -> tuple[str, ...]:
        """Fingertip frames, in the order of the force vectors."""
        return self.force.fingertips

    @property
    def holding(self) -> np.ndarray:
        """Which tips hold (fixed active contacts at the last :meth:`sync`), a copy."""
        return self._holding.copy()

    def reset(self, q_ref: ArrayLike) -> None:
        """Clear the integrators; ``q_d`` starts at ``q_ref`` (the robot's configuration)."""
        self.force.reset()
        self._last_q_ref = as_vector("q_ref", q_ref, self.force.robot.nq).copy()
        self._desired = None
        self._steps = self._step = 0

    def sync(self, controller: Any) -> None:
        """Follow stage 1's grasp: a fixed active contact is *holding* (for the planner)."""
        grasp, tips = controller.grasp, self.fingertips
        holding = np.zeros(len(tips), dtype=bool)
        for contact, active in zip(grasp.contacts, grasp.active):
            if contact.tip in tips:
                holding[tips.index(contact.tip)] = active and not contact.contact_type.sliding
        self._holding = holding
        self.force.holding = holding.tolist()

    def command(self, command: References, reading: Reading | None = None, steps: int = 1) -> None:
        """Take stage 1's references for the next ``steps`` torque-loop steps.

        ``q_d`` moves linearly over the steps from the last command's (or the reset's) to
        this one's; ``qdot_d`` and ``f_d`` hold. With a grasp force planner, the holding
        tips' ``f_d`` are planned from ``reading`` (the sensors at the tick's start).

        Raises:
            InvalidInput: for references of the wrong shape or with a non-finite value.
        """
        robot = self.force.robot
        q_ref = as_vector("command.q", command.q, robot.nq)
        qdot_ref = as_vector("command.qdot", command.qdot, robot.nv)
        f_d = as_vector("command.forces", command.forces, len(self.fingertips))
        if self.planner is not None and reading is not None:
            sensed = self._stand_in(reading.forces, self._desired)
            if isinstance(self.planner, FrictionGraspForcePlanner):  # 3-D, with friction
                f_d = self.planner.plan(
                    reading.points, reading.normals, sensed, f_d, self._holding & (f_d > 0.0),
                    active=reading.touching, center=reading.object_position,
                )  # fmt: skip
            else:
                f_d = self.planner.plan(
                    reading.points, reading.normals, sensed, f_d, self._holding & (f_d > 0.0),
                    active=reading.touching, object_position=reading.object_position,
                    object_yaw=reading.object_yaw,
                )  # fmt: skip
        self.planned_forces = f_d.copy()
        self._desired = f_d
        self._start = q_ref if self._last_q_ref is None else self._last_q_ref
        self._q_ref, self._qdot_ref = q_ref, qdot_ref
        self._steps, self._step = max(1, int(steps)), 0
        self._last_q_ref = q_ref.copy()

    def torques(
        self,
        t: float,
        q: FloatArray,
        qdot: FloatArray,
        sensed_forces: Sequence[float],
        normals: Sequence[Sequence[float]],
    ) -> FloatArray:
        """Motor torques (nv,) (N m) of one torque-loop step, advancing the integrals.

        Args:
            t: Time (s) (kept as :attr:`time`).
            q: Measured joint positions (nq,) (rad).
            qdot: Measured joint velocities (nv,) (rad/s).
            sensed_forces: Sensed normal forces, one per fingertip (N); NaN: no reading.
            normals: Outward unit contact normals, one (x, y, z) per fingertip.

        Raises:
            InvalidInput: before the first :meth:`command`.
        """
        f_d = self._desired
        if f_d is None:
            raise InvalidInput("stage 2 has no references: call command() first")
        self._step = step = min(self._step + 1, self._steps)
        start, q_ref, steps = self._start, self._q_ref, self._steps
        # q_d along the tick, from the last reference to this one (exact for Euler)
        q_step = q_ref if step == steps else start + (step / steps) * (q_ref - start)
        force = self.force
        law = force._law(q_step, self._qdot_ref, f_d, self.period)
        tips = force.kinematics(q, qdot)
        self._tips, self._normals, self.time = tips, normals, t
        sensed = self._stand_in(sensed_forces, f_d)
        return law(q, qdot, sensed, normals, tips, tips.positions.tolist())

    def derivatives(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``dtau/dq`` (nv, nv), ``dtau/dv`` (nv, nv) and ``dtau/df_m`` (nv, N) of the last step.

        The law's own terms at fixed sensed forces: the fingertip stiffness
        ``-k_P J_i^T J_i`` (``-k_P J_i^T (I - (1 - r) n_i n_i^T) J_i`` on a force-controlled
        tip with ``ForceGains.normal_position`` ``r``) and finger damping ``-k_d`` on each
        finger, the arm's computed torque ``-M_aa (k_a, d_a)``; and the ``k_F`` feedback of
        the sensed forces, ``k_F J_i^T n_i`` on finger ``i`` (and the arm with the
        feedforward) for the tips under force control. Left out, as not stiff: the turning of
        the normals, gravity's configuration dependence and the integrals' steps (``k_I h``,
        the arm's ``M_aa k_ia h``).

        Raises:
            InvalidInput: before the first :meth:`torques` step.
        """
        tips = self._tips
        if tips is None:
            raise InvalidInput("stage 2 has not run a step yet: no derivatives")
        self._follow_gains()
        force, gains = self.force, self.force.gains
        mass = force.mass_matrix()  # of the last step's law, M(q) (S^T M S with couplings)
        arm_mass = mass * self._arm_pairs
        J = tips.jacobians[:, :3, :]
        J_rows = J.reshape(-1, force.robot.nv)
        dtau_dq = -(
            gains.position * ((J_rows * force._finger_rows).T @ J_rows)
            + gains.arm_stiffness * arm_mass
        )
        dtau_dv = -(self._finger_damping + gains.arm_damping * arm_mass)
        assert self._desired is not None
        u = np.einsum("kij,ki->kj", J, np.asarray(self._normals, dtype=float))  # J_k^T n_k
        if gains.normal_position != 1.0:  # k_P (I - (1 - r) n n^T) on the force-controlled tips
            cut = gains.position * (1.0 - gains.normal_position) * (self._desired > 0.0)
            dtau_dq += ((cut[:, None] * force._finger_mask) * u).T @ u
        feedback = gains.force * (self._desired > 0.0)
        dtau_dforce = ((feedback[:, None] * self._push_masks) * u).T
        return dtau_dq, dtau_dv, dtau_dforce

    def _follow_gains(self) -> None:
        """The gain-dependent matrices, rebuilt when the gains are replaced."""
        gains = self.force.gains
        if gains is self._gains:
            return
        masks = self.force._finger_mask
        self._push_masks = masks + self._arm_columns if gains.arm_force_feedforward else masks
        self._finger_damping = np.diag(gains.damping * self.force._finger_columns)
        self._gains = gains

    @staticmethod
    def _stand_in(forces: Sequence[float], desired: FloatArray | None) -> list[float]:
        """The readings with each missing one (NaN) replaced by the desired force (or 0)."""
        values = list(forces)
        if all(f == f for f in values):
            return values
        stand_in = [0.0] * len(values) if desired is None else desired.tolist()
        return [s if f != f else f for f, s in zip(values, stand_in)]


def run_tick(stage2: Stage2Controller, plant: TorquePlant, command: References) -> None:
    """One stage-1 tick: stage 2 at each of the plant's physics steps, from its sensors.

    The call pattern of :func:`wbqp.simulate` (and of :meth:`~wbqp.plants.BulletPlant.apply`):
    ``command`` with the reading at the tick's start, then per step ``sense``,
    :meth:`~Stage2Controller.torques` (and :meth:`~Stage2Controller.derivatives` for an
    implicit step), ``step``; a last ``sense`` leaves the readings of the tick's end.

    Raises:
        InvalidInput: if stage 2's period is not the plant's physics step.
    """
    if not math.isclose(stage2.period, plant.time_step, rel_tol=1e-9):
        raise InvalidInput(
            f"stage 2's period is {stage2.period * 1e3:g} ms, the plant's physics step "
            f"{plant.time_step * 1e3:g} ms"
        )
    stage2.command(command, plant.reading, plant.substeps)
    implicit = plant.needs_derivatives
    for _ in range(plant.substeps):
        r = plant.sense()
        tau = stage2.torques(r.time, r.q, r.qdot, r.forces, r.normals)
        if implicit:
            plant.step(tau, *stage2.derivatives())
        else:
            plant.step(tau)
    plant.sense()
